# docs/results/control.md, "n-step SAC": the n of the `nstep` method, chosen by mean AUC on
# Pendulum and Acrobot between n = 3 and n = 5 (docs/results/control/nstep_select/).
description: >-
  n-step SAC with n = 3 and n = 5 on Pendulum and Acrobot, seeds 0-1, the evidence
  protocol's budget and overrides
results: docs/results/control.md
base: evidence
envs: [pendulum, acrobot]
methods: [nstep3, nstep5]
seeds: [0, 1]
