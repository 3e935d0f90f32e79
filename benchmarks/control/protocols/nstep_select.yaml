# docs/results/control.md, "n-step SAC": the n of the `nstep` method, chosen between n = 3
# and n = 5 on Pendulum and Acrobot, seeds 0-1 (docs/results/control/nstep_select/): the n
# with the larger mean, over the two envs, of its AUC gain over SAC's on the same seeds
# relative to SAC's |AUC|. The sac runs are the evidence sweep's (same protocol), copied.
description: >-
  n-step SAC with n = 3 and n = 5 beside SAC on Pendulum and Acrobot, seeds 0-1, the
  evidence protocol's budget and overrides
results: docs/results/control.md
base: evidence
envs: [pendulum, acrobot]
methods: [sac, nstep3, nstep5]
seeds: [0, 1]
wall_runs: {}
