# @package _global_
# MVE baseline for free (Remark 2): γ = 0 with a single-step Gaussian model.
#   python recipes/sac_gmve.py +preset=mve
defaults:
  - override /gamma_model: gaussian

name: sac_mve
gmve:
  model_gamma: 0.0
  # the classic MVE baseline (Feinberg et al. 2018, H = 1): one model sample, no weighting
  # (the γ-MVE defaults use STEVE's weights over M = 4 rollouts)
  horizon_weighting: last
  num_samples: 1
