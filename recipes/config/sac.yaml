# The SAC baseline: the same recipe and config, TD(0) value targets, no γ-model.
defaults:
  - sac_gmve
  - _self_

name: sac
value_target: td0
