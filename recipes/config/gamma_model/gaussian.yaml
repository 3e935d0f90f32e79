# Single-step Gaussian dynamics model: with gmve.model_gamma=0 this is MVE (Remark 2).
type: gaussian
hidden_sizes: [256, 256]
delta: true
objective: mle
batch_size: 256
num_samples: 1
sigma: 0.1
lr: 1.0e-3
tau: 0.005
burn_in_model_gamma: 0.0
burn_in_steps: 0
ramp_steps: 0
