# Longer horizons by composition from a shorter discount: the held-out protocol's policies,
# starts, truth and rewards on Reacher; gamma-models trained at 0.9 composed to 0.99 (H = 44
# for a tail weight <= 1 %), beside the same rule's models trained at 0.99; the "c" variants are
# stopped on the validation goal rewards' error of their composition to 0.99. No critics: the
# held-out protocol's critic rows are the reference (same policies, starts, truth and rewards).
description: >-
  Reacher's gamma-models trained at gamma 0.9, stopped on their own or on their composition's
  validation error, composed to 0.99 by Theorem 1, beside the 0.99 models; no critics
results: docs/results/reward_transfer.md
base: heldout
envs: [reacher]
gammas: [0.9, 0.99]
fm_model: fm_td2@w256x3m2g
flow_model: flow_mle@g
extra_models: gamma_model_fm_c=fm_td2@w256x3m2c,gamma_model_flow_c=flow_mle@c
compose_from: 0.9
compose_methods: ""
critics: false
multihead: false
also_support: false
