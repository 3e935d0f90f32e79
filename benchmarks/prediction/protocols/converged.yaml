# The default: the tables of docs/results/prediction.md, committed in
# docs/results/prediction/converged/ (python -m benchmarks.prediction.quality --out there).
description: >-
  the spline flow and the 256 x 3 flow-matching field with 2 midpoint steps at gamma = 0.95 and
  0.99 on Pendulum, Acrobot and Reacher, trained to convergence (at most 10,000 updates) under
  the validation-reward rule and scored on the data's support, the gamma = 0.95 models also
  composed to 0.99; 32 validation and 32 reported starts, with the sampling floor
results: docs/results/prediction.md
envs: [pendulum, acrobot, reacher]
gammas: [0.95, 0.99]
# the "g" variants: stopped on the validation goal rewards' value error, scored on the data's
# support (docs/results/learning_curves.md chose both; the plain labels keep the EMD rule)
models: [flow_mle@g, fm_td2@w256x3m2g]
floor: true
# generative TD converges like fitted value iteration: about one Bellman step per 1/tau
# updates, so a fixed budget is too short at gamma = 0.99; evaluate every 500 updates on the
# validation starts, stop after 4 evaluations without a 2 % improvement (counted from the
# final gamma) and keep the best state
steps: 10000
tau: 0.05
converge: true
eval_every: 500
patience: 4
min_rel: 0.02
monitor: emd
val_goals: 16
val_goal_seed: 1
# Theorem 1: each gamma = 0.95 model composed to 0.99, H the smallest with a tail weight <= 1 %
compose_from: 0.95
compose_tail: 0.01
save_models: true
# 32 starts per set: with 8, flow matching's Pendulum value error read 0.60x the flow's,
# with 32 it is 1.66x (docs/ablations.md)
starts: 32
val_starts: 32
samples: 512
policy_frames: 6000
