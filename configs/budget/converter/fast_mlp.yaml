# the least-squares linear map first, the MLP on what it leaves
linear_path: true
epochs: 100
lr: 1.0e-3
lr_step: 30
lr_gamma: 0.6
