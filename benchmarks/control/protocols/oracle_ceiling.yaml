# γ-MVE's ceiling at these budgets: the exact γ-model in the control loop, with the recipe's
# default target and with the paper's, on the envs where n-step SAC leads (MountainCar and
# Acrobot), the evidence protocol. The evidence sweep's sac, gmve and nstep runs (and its
# sac_wall, nstep's wall-time baseline) are read from the same run folder, so the table sets the
# ceiling beside them; SAC again on seed 0 of each env (sac_wall3) is the oracle rows' same-sweep
# wall-time baseline (benchmarks/control/methods.py: WALL_BASELINE).
description: >-
  the exact gamma-model (gamma_model=simulator) with the default and the paper's gamma-MVE
  target on MountainCar and Acrobot, seeds 0-4, the evidence protocol's budget and overrides
results: docs/results/control.md
base: evidence
envs: [mountaincar, acrobot]
methods: [sac, gmve, nstep, gmve_default_oracle, gmve_paper_oracle]
wall_runs: {sac_wall: [0], sac_wall3: [0]}
