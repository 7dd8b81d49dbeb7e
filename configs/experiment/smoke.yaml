# @package _global_
# CPU seconds: the whole pipeline on tiny budgets, to try the command line and to test it.
# Numbers from it say nothing about quality.
experiment_name: smoke
