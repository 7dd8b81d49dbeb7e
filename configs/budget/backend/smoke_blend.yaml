latent:
  n_frames: 80
  collapse: null
