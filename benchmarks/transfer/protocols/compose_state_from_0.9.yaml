# Longer horizons by composition, with the samples on the env's valid states: the
# compose_from_0.9 protocol (Reacher, gamma-models trained at 0.9 composed to 0.99 with H = 44,
# beside the 0.99 models; no critics) with the "gs" variants, whose samples are also kept on
# Reacher's valid states (the target kept from the conditioning state, the fingertip
# recomputed from the joint angles), in the stopping rule's scores and in the table's.
description: >-
  Reacher's gamma-models on its valid states (target kept, fingertip from the joint angles),
  trained at gamma 0.9 and composed to 0.99 by Theorem 1, beside the 0.99 models; no critics
results: docs/results/reward_transfer.md
base: compose_from_0.9
fm_model: fm_td2@w256x3m2gs
flow_model: flow_mle@gs
extra_models: ""
