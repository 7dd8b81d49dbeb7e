conv_channels: [128, 64, 64, 64, 1]
epochs: 80
lr: 1.0e-4
lr_step: 10
lr_gamma: 0.5
batch_size: 30
