epochs: 3
lr: 1.0e-3
