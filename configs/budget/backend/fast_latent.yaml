n_frames: 1000
