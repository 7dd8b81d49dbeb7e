n_pairs: 60
