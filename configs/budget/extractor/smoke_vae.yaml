conv_channels: [8, 4, 1]
hidden: 32
epochs: 1
lr: 1.0e-3
