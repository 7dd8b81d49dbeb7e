n_frames: 80
