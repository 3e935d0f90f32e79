# The ceiling without the TD(0) warm-up: the exact γ-model with the paper's target from the
# first update (the recipe trains on TD(0) for 2,000 updates so that a learned γ-model has
# trained before it is read; an exact one needs no such wait), on the envs where n-step SAC
# leads, the evidence protocol. Read with the ceiling's rows (protocols/oracle_ceiling.yaml)
# from the evidence sweep's run folder; SAC again on seed 0 of each env (sac_wall4) is its
# same-sweep wall-time baseline.
description: >-
  the exact gamma-model with the paper's gamma-MVE target from the first update (no TD(0)
  warm-up) on MountainCar and Acrobot, seeds 0-4, the evidence protocol's budget and overrides
results: docs/results/control.md
base: evidence
envs: [mountaincar, acrobot]
methods: [sac, nstep, gmve_paper_oracle, gmve_paper_oracle_now]
wall_runs: {sac_wall: [0], sac_wall3: [0], sac_wall4: [0]}
