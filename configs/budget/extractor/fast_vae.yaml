# CPU budget: the seed's layout at quarter-width graph convolutions and, beside it, a fixed linear
# path from the frames' principal components (the graph branch starts at zero and learns what
# that path leaves; the weights of the best epoch are kept, the start included); codes sized
# above a rig's rank (51 ARKit shapes); MSE (L1 on mostly still vertices pulls every output to the
# neutral: the old fast VAE collapsed); a KL weight that leaves the reconstruction in charge
conv_channels: [32, 16, 16, 16, 1]
latent_dim: 64
pca_path: true
keep_best: true
patience: 1         # stop at the first epoch that does not beat the best check (none beat the start on the benchmark's 258 fits)
loss: mse
kl_weight: 1.0e-7
epochs: 4
lr: 1.0e-4
lr_step: 5
lr_gamma: 0.5
batch_size: 30
