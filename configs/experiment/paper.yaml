# @package _global_
# The seed paper's numbers (Wang et al. 2023): 4,800 frames, VAE 80 epochs at lr 1e-4 halved every
# 10, batch 30; MLP 50 epochs at lr 1e-4 x0.6 every 10; 900 pairs. They are the plugins' signature
# defaults; configs/budget/*/paper_*.yaml restate them so that the run's config shows them.
experiment_name: paper
