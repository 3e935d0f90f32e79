# γ-MVE on n-step windows (gmve_nstep: the recipe's default target at the end of a 3-step
# window, n chosen in protocols/gmve_nstep_select.yaml) on the four envs, the evidence protocol.
# The evidence sweep's sac, gmve and nstep runs (and sac_wall, nstep's wall-time baseline) are
# read from the same run folder, so the table sets gmve_nstep beside them; SAC again on seed 0
# of each env (sac_wall5) is gmve_nstep's same-sweep wall-time baseline
# (benchmarks/control/methods.py: WALL_BASELINE).
description: >-
  gamma-MVE on 3-step windows on Pendulum, MountainCar, Acrobot and Reacher, seeds 0-4, the
  evidence protocol's budget and overrides
results: docs/results/control.md
base: evidence
methods: [sac, gmve, nstep, gmve_nstep]
wall_runs: {sac_wall: [0], sac_wall5: [0]}
