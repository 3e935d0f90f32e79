# SAC + γ-MVE (Janner et al. 2020, Algorithm 3). Every field can be overridden on the command
# line, e.g.  python recipes/sac_gmve.py env=reacher gmve.horizon=3 seed=2
defaults:
  - env: pendulum
  - gamma_model: flow
  - _self_

name: sac_gmve            # run name prefix
value_target: gmve        # gmve: γ-MVE targets (GammaMVEEstimator); td0: SAC's own TD(0) targets
seed: 0
device: auto              # auto (CUDA if present) | cpu | cuda
compile: false            # torch.compile the γ-model's kernels and the SAC loss (docs/results/speed.md)
compile_backend: inductor # torch.compile backend (eager: dynamo only, to debug graph breaks)
compile_sac_loss: false   # with compile: also the SAC loss (slower on CPU, measured; try on GPU)
resume: false             # continue from ${run_dir}/checkpoints/last.pt
run_dir: outputs/${name}/${env.name}/seed${seed}

collector:
  total_frames: 10000     # environment steps
  frames_per_batch: 200   # steps collected between rounds of updates
  init_random_frames: 1000  # uniform-random actions first
  num_workers: 1          # >1: several env processes (local: MultiSyncCollector)
  backend: local          # local: Collector / MultiSyncCollector on this machine |
                          # ray: TorchRL RayCollector, num_workers remote collectors (1 CPU each;
                          # pip install "torchrl-gamma[ray]"), policy weights pushed after
                          # every round of updates, as with the local collectors
  ray_address: null       # ray: join this cluster (e.g. auto, or head-ip:6379); null: start a
                          # local Ray instance with num_workers CPUs

replay_buffer:
  size: 200000
  batch_size: 256         # SAC batch

optim:
  utd_ratio: 1.0          # gradient steps per environment step
  lr: 3.0e-4
  gamma: 0.99             # value discount γ̃
  tau: 0.005              # target critics' Polyak rate
  nstep: 1                # n-step windows for SAC's critics (1: one-step targets); > 1
                          # needs one local collector worker; with gmve the critics expand
                          # at the window's end, the models train on the one-step pairs
  alpha_init: 1.0
  loss_function: smooth_l1  # critic regression: l2 (the paper's ½(Q - y)²: fits the target's
                          # mean) | smooth_l1 (TorchRL's default, Huber δ = 1: ±1 gradients once
                          # |Q - y| > 1, towards the median) | l1

network:
  hidden_sizes: [256, 256]

gmve:
  model_gamma: 0.8        # γ of the γ-model (paper's control setting)
  horizon: 1              # H
  num_samples: 4          # M rollouts per next state (the paper: 1; 4 for the weighting below)
  reward: analytic        # analytic (the env's known reward) | learned (RewardModel)
  reward_convention: departure
  reward_lr: 1.0e-3
  warmup_updates: 2000    # TD(0) targets until the γ-model has had this many updates
  switch_on_updates: 0    # then mix TD(0) out linearly over this many updates (0: at once)
  # Default chosen by measurement (docs/results/control.md, docs/ablations.md): STEVE's
  # weights were the only setting at or above SAC's mean AUC on both Pendulum and Acrobot over
  # 5 seeds. The paper's setting is horizon_weighting=last num_samples=1 (gmve_paper).
  horizon_weighting: inverse_variance
                          # last: the H-step γ-MVE value | mean: mean of horizons 0..H (MVE) |
                          # inverse_variance: STEVE's per-transition 1/variance weights over
                          # horizons 0..H (needs num_samples >= 2; logs gmve/weight_h<h>) |
                          # shrinkage: V̂_0 + β (V̂_H - V̂_0) per transition, β = max(0, 1 -
                          # (s²/M) / d̄²) over the M paired rollout differences (needs
                          # num_samples >= 2; logs gmve/weight_h<h>) |
                          # [w0,...,wH]: fixed convex weights over horizons 0..H ([1,0]: TD(0)
                          # with V(s') averaged over the M rollouts' next actions)
  clamp_to_observation_spec: true  # project γ-model samples into the env's observation box
                                   # (and (cos, sin) pairs onto the unit circle)
  oracle_diagnostic: false  # log the learned γ-MVE target's bias / rmse against an exact
                            # (simulated) γ-model's on the logged steps (pendulum, mountaincar,
                            # acrobot); does not change training (forked RNG)
  oracle_diagnostic_samples: 32  # rollouts per target in that comparison (beats the noise)

logger:
  backend: wandb          # wandb | csv | tensorboard
  mode: offline           # wandb mode: offline keeps everything on this machine
  project: torchrl-gamma
  eval_every: 2000        # frames between deterministic evaluations
  eval_episodes: 2

checkpoint:
  every: 4000             # frames between checkpoints (and one at the end)

hydra:
  run:
    dir: ${run_dir}
  output_subdir: hydra
  job:
    chdir: false
