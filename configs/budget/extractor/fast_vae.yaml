# CPU budget: the seed's layout with half-width graph convolutions and, beside it, a linear path
# started at the frames' principal components (the graph branch starts at zero and learns what
# that path leaves); codes sized above a rig's rank (51 ARKit shapes), MSE (L1 on mostly still
# vertices pulls every output to the neutral: the fast VAE collapsed), a KL weight that leaves
# the reconstruction in charge, 4 epochs at the seed's rate
conv_channels: [64, 32, 32, 32, 1]
latent_dim: 64
pca_path: true
loss: mse
kl_weight: 1.0e-7
epochs: 4
lr: 1.0e-4
lr_step: 5
lr_gamma: 0.5
batch_size: 30
