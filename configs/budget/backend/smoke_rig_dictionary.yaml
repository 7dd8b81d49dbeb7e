n_frames: 200
iterations: 2
