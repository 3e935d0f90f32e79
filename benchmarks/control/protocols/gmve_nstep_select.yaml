# The n of γ-MVE on n-step windows, chosen between n = 3 and n = 5 on Pendulum and Acrobot,
# seeds 0-1, as n-step SAC's n was (protocols/nstep_select.yaml): the n with the larger mean,
# over the two envs, of its AUC gain over SAC's on the same seeds relative to SAC's |AUC|. The
# sac and nstep runs are the evidence sweep's (same protocol), copied into the run folder.
description: >-
  gamma-MVE with n = 3 and n = 5 step windows on Pendulum and Acrobot, seeds 0-1, the evidence
  protocol's budget and overrides
results: docs/results/control.md
base: evidence
envs: [pendulum, acrobot]
methods: [sac, nstep, gmve_nstep3, gmve_nstep5]
seeds: [0, 1]
wall_runs: {}
