# γ-MVE's ceiling at these budgets: the exact γ-model in the control loop, with the recipe's
# default target and with the paper's, beside n-step SAC's envs (MountainCar and Acrobot, where
# n-step SAC leads), the evidence protocol; SAC again in the same sweep for wall times.
description: >-
  the exact gamma-model (gamma_model=simulator) with the default and the paper's gamma-MVE
  target on MountainCar and Acrobot, seeds 0-4, the evidence protocol's budget and overrides
results: docs/results/control.md
base: evidence
envs: [mountaincar, acrobot]
methods: [gmve_default_oracle, gmve_paper_oracle, sac_wall3]
wall_runs: {}
