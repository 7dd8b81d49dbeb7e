n_pairs: 900
