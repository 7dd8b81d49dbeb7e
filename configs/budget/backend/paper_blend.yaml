latent:
  n_frames: 4800
