# Levers for γ-MVE on n-step windows where it trails n-step SAC (Acrobot), seeds 0-1, the
# evidence protocol: the exact γ-model with the paper's target on the same 3-step windows (what
# any γ-model could give this combination) and the 2-step flow-matching γ-model with the paper's
# one-sample value (at gmve_fm2's cost). Its runs sit beside the evidence sweep's and the
# gmve_nstep sweep's (sac, nstep, gmve_nstep on the same seeds) in their run folder.
description: >-
  gamma-MVE on 3-step windows with the exact gamma-model and with the 2-step flow-matching
  gamma-model, the paper's target, on Acrobot, seeds 0-1, the evidence protocol's budget and
  overrides
results: docs/results/control.md
base: evidence
envs: [acrobot]
methods: [sac, nstep, gmve_nstep, gmve_paper_oracle_nstep, gmve_fm2_nstep]
seeds: [0, 1]
wall_runs: {}
