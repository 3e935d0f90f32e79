# Tiny networks and budgets: seconds per run, for the tests (--smoke).
description: sac and gmve on Pendulum, seeds 0 and 1, 300 steps, tiny networks
base: evidence
envs: [pendulum]
methods: [sac, gmve]
seeds: [0, 1]
wall_runs: {}
frames: 300
last_overrides:
  - collector.init_random_frames=100
  - replay_buffer.batch_size=32
  - network.hidden_sizes=[32,32]
  - ++gamma_model.hidden_sizes=[16]
  - ++gamma_model.num_layers=2
  - ++gamma_model.batch_size=32
  - ++gamma_model.burn_in_steps=20
  - ++gamma_model.ramp_steps=20
  - gmve.warmup_updates=50
  - logger.eval_every=100
  - logger.eval_episodes=1
  - checkpoint.every=100
