# The table of docs/results/reward_transfer.md: the prediction benchmark's converged policies,
# starts and gamma-model training rule, at two discounts; 16 held-out goal rewards per env.
description: >-
  the flow-matching field and the spline flow, trained to convergence without rewards, against
  per-reward fitted-Q critics at equal total and equal per-reward compute, on Pendulum,
  Acrobot and Reacher at gamma 0.95 and 0.99, 16 held-out goal rewards plus the env's own
results: docs/results/reward_transfer.md
envs: [pendulum, acrobot, reacher]
gammas: [0.95, 0.99]
fm_model: fm_td2@w256x3m2
flow_model: flow_mle
# the prediction benchmark's rule (docs/results/learning_curves.md): stopped on validation
# goal rewards, scored on the data's support; their gamma = 0.95 models composed to 0.99
extra_models: gamma_model_fm_val=fm_td2@w256x3m2g,gamma_model_flow_val=flow_mle@g
compose_from: 0.95
compose_tail: 0.01
compose_methods: gamma_model_fm_val,gamma_model_flow_val
budget_model: fm
prediction_protocol: converged
num_goals: 16
goal_seed: 0
model_samples: 512
eval_repeats: 3
# K = 1: each critic given the whole budget; K = 17 (16 held-out + the env's): equal total
ks: [1, 2, 4, 8, 16, 17]
multihead: true
# SAC's critic: 256 x 256 ReLU, Adam 3e-4, batch 256, target rate 0.005
critic_hidden: "256,256"
critic_batch: 256
critic_lr: 3.0e-4
critic_tau: 0.005
critic_max_updates: 0
seed: 0
# per-reward critics per task: a killed run loses one chunk's training at most (each critic's
# budget is the gamma-model's training time, so 6 critics cost about 6 times that)
critic_chunk: 6
