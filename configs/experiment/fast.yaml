# @package _global_
# CPU minutes for the demo pair on 2 cores: fewer frames, fewer epochs, higher learning rates
# (configs/budget/*/fast_*.yaml). The default.
experiment_name: fast
