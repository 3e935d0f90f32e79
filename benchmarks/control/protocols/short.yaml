# The protocol of the archived ablation tables (docs/results/archive/control_short,
# control_steve, control_oracle, control_oracle2; read on docs/ablations.md), superseded by
# the evidence protocol: 3 seeds, 6,000 steps on Pendulum, 4,000 on the other envs with the
# gamma-model's schedule halved, and a Pendulum sweep.
description: >-
  sac, mve and gmve on four envs, seeds 0-2, Pendulum 6,000 steps with the recipe's
  schedule, the others 4,000 with gamma burn-in 500, ramp 500 and TD(0) warm-up 1,000
  updates; the sweep methods on Pendulum
results: docs/ablations.md
base: evidence
# the archived tables' methods, not the ones the evidence protocol gained later
methods: [sac, mve, gmve]
wall_runs: {}
sweep: [gmve_g0.5, gmve_h3, gmve_fm]
seeds: [0, 1, 2]
frames: {pendulum: 6000, mountaincar: 4000, acrobot: 4000, reacher: 4000}
env_overrides:
  # ++: set, or add to groups without it (the simulator gamma-model); ignored by SAC
  mountaincar: &halved
    - ++gamma_model.burn_in_steps=500
    - ++gamma_model.ramp_steps=500
    - gmve.warmup_updates=1000
  acrobot: *halved
  reacher: *halved
