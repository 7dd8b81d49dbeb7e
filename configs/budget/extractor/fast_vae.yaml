# CPU budget: the seed's layout with half-width graph convolutions, fewer epochs, a higher rate
conv_channels: [64, 32, 32, 32, 1]
epochs: 12
lr: 1.0e-3
lr_step: 5
lr_gamma: 0.5
batch_size: 30
