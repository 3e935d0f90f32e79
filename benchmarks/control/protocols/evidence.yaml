# The default: the table of docs/results/control.md ("Four envs, 10,000 steps"), committed
# with its runs in docs/results/control/evidence/.
description: >-
  sac, mve, gmve, n-step SAC and gamma-MVE with a 2-step flow-matching gamma-model on Pendulum,
  MountainCar, Acrobot and Reacher, seeds 0-4, 10,000 environment steps each, the recipe's own
  gamma-model schedule; only what an env requires is overridden (Reacher's learned reward for
  gamma-MVE)
results: docs/results/control.md
envs: [pendulum, mountaincar, acrobot, reacher]
methods: [sac, mve, gmve, nstep, gmve_fm2]
# SAC again, one seed per env, in the sweeps that added nstep and gmve_fm2: the wall times of a
# table row compare with the SAC runs of its own sweep (benchmarks/control/methods.py:
# WALL_BASELINE)
wall_runs: {sac_wall: [0], sac_wall2: [0]}
sweep: []
sweep_env: pendulum
seeds: [0, 1, 2, 3, 4]
# one budget for every env (or env: frames); at 10,000 steps every method is past the
# gamma-model's schedule (burn-in 1,000, ramp 1,000, TD(0) warm-up 2,000 updates) for 7,000
frames: 10000
# every run: the evaluations the table reads (5 deterministic episodes every 500 steps)
overrides:
  - logger.backend=csv
  - logger.eval_every=500
  - logger.eval_episodes=5
  - collector.frames_per_batch=100
  - checkpoint.every=1000
# env -> overrides after the protocol's, before the method's
env_overrides: {}
# after the method's: what holds whatever a method sets
last_overrides: []
