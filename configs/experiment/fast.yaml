# @package _global_
# CPU minutes for the demo pair on 2 cores: fewer frames, fewer epochs, higher learning rates
# (configs/budget/*/fast_*.yaml). The default. Its latent pipeline uses offset features (a
# blendshape rig is linear in them: a linear latent path holds it exactly, DR's holds ARKit
# shapes at 0.13 relative error with 64 codes) and pairs made by deformation transfer
# (miner=transfer) instead of mined; features=dr miner=landmark choose the seed's.
defaults:
  - override /features: offsets
  - override /miner: transfer
experiment_name: fast
