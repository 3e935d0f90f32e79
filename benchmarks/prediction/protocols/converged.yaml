# The default: the table of docs/results/prediction.md ("Gamma = 0.99, trained to
# convergence"); the committed runs are in docs/results/archive/prediction_converged/round4/, where each
# env and model ran as a command of its own and a merge joined them.
description: >-
  the spline flow and the 256 x 3 flow-matching field with 2 midpoint steps at gamma = 0.99
  on Pendulum, Acrobot and Reacher, trained to convergence (at most 10,000 updates), 32
  validation and 32 reported starts, with the sampling floor
results: docs/results/prediction.md
envs: [pendulum, acrobot, reacher]
gammas: [0.99]
models: [flow_mle, fm_td2@w256x3m2]
floor: true
# generative TD converges like fitted value iteration: about one Bellman step per 1/tau
# updates, so a fixed budget is too short at gamma = 0.99; train until the validation EMD
# stops improving (2 % over 4 evaluations 500 updates apart) and keep the best state
steps: 10000
tau: 0.05
converge: true
eval_every: 500
patience: 4
min_rel: 0.02
monitor: emd
# 32 starts per set: with 8, flow matching's Pendulum value error read 0.60x the flow's,
# with 32 it is 1.66x (docs/ablations.md)
starts: 32
val_starts: 32
samples: 512
policy_frames: 6000
