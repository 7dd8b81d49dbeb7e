epochs: 100
lr: 1.0e-3
lr_step: 30
lr_gamma: 0.6
