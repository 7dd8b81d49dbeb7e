epochs: 50
lr: 1.0e-4
lr_step: 10
lr_gamma: 0.6
