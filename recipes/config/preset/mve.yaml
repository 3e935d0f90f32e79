# @package _global_
# MVE baseline for free (Remark 2): γ = 0 with a single-step Gaussian model.
#   python recipes/sac_gmve.py +preset=mve
defaults:
  - override /gamma_model: gaussian

name: sac_mve
gmve:
  model_gamma: 0.0
