n_frames: 600
