# Levers for γ-MVE on n-step windows where it trails n-step SAC (Acrobot), seeds 0-1, the
# evidence protocol: the exact γ-model with the paper's target on the same 3-step windows (what
# any γ-model could give this combination) and on n-step SAC's 5-step windows, and the 2-step
# flow-matching γ-model with the paper's one-sample value (at gmve_fm2's cost). Its runs sit
# beside the evidence sweep's and the gmve_nstep sweep's (sac, nstep, gmve_nstep on the same
# seeds) in their run folder; SAC again on seed 0 (sac_wall6) for same-sweep wall times.
# A second round, after the first: the exact γ-model on 5-step windows with 4 samples per
# target (its one-sample target's noise) and the 2-step flow-matching γ-model on 5-step windows;
# a third: the flow-matching γ-model on 5-step windows with 4 samples per target.
description: >-
  gamma-MVE with the paper's target on 3- and 5-step windows, with the exact gamma-model and
  with the 2-step flow-matching gamma-model, one or four samples per target, on Acrobot,
  seeds 0-1, the evidence protocol's budget and overrides
results: docs/results/control.md
base: evidence
envs: [acrobot]
methods: [sac, nstep, gmve_nstep, gmve_paper_oracle_nstep, gmve_paper_oracle_nstep5,
  gmve_fm2_nstep, gmve_paper_oracle_nstep5_m4, gmve_fm2_nstep5, gmve_fm2_nstep5_m4]
seeds: [0, 1]
wall_runs: {sac_wall: [0], sac_wall6: [0]}
