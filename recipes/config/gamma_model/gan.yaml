type: gan
noise_dim: 16
hidden_sizes: [256, 256]
delta: true
objective: lsgan
batch_size: 128
num_samples: 32           # paper: 512 (slow on CPU)
sigma: 0.1
lr: 1.0e-4
tau: 0.005
burn_in_model_gamma: 0.5
burn_in_steps: 1000
ramp_steps: 1000
