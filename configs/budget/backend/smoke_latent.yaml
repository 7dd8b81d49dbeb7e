n_frames: 80
collapse: null   # a one-epoch VAE is a collapsed one: smoke runs try the command line, not the quality
