# Longer horizons by composition, the composed horizon in view: the held-out protocol's
# policies, starts, truth and rewards on Reacher; gamma-models trained at 0.95 and stopped on
# the validation goal rewards' error of their composition to 0.99 (the "c" variants), composed
# to 0.99 (H = 21 for a tail weight <= 1 %). The models stopped on their own 0.95 error and
# their composition are the held-out protocol's rows; no critics: its critic rows are the
# reference (same policies, starts, truth and rewards).
description: >-
  Reacher's gamma-models trained at gamma 0.95, stopped on their composition's validation
  error, composed to 0.99 by Theorem 1; no critics
results: docs/results/reward_transfer.md
base: heldout
envs: [reacher]
gammas: [0.95, 0.99]
fm_model: ""
flow_model: ""
extra_models: gamma_model_fm_c=fm_td2@w256x3m2c,gamma_model_flow_c=flow_mle@c
compose_from: 0.95
compose_methods: ""
critics: false
multihead: false
also_support: false
