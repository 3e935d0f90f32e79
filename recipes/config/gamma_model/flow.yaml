# Conditional neural spline flow γ-model, sized for a laptop CPU (paper: 6 layers, 3x256).
type: flow
num_layers: 4
num_bins: 16
hidden_sizes: [128, 128]
delta: true
objective: mle
batch_size: 256           # paper: 1024
num_samples: 1
sigma: 0.1
lr: 1.0e-3
tau: 0.005
burn_in_model_gamma: 0.5        # train at this γ first (released code's burn-in) ...
burn_in_steps: 1000       # ... for this many updates, then ...
ramp_steps: 1000          # ... raise it linearly to gmve.model_gamma
