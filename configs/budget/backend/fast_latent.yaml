n_frames: 600
geometric: hybrid   # each shape leans on it where the target's latent space does not hold it
