# codes above a rig's rank (51 ARKit shapes), as the fast VAE's: 25 cannot hold them
latent_dim: 64
