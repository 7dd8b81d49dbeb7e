latent:                             # the learned member at the fast budget (as fast_latent.yaml)
  n_frames: 600
  geometric: hybrid
