# Flow-matching γ-model trained by TD²-CFM (Farebrother et al. 2025, Temporal Difference Flows):
#   python recipes/sac_gmve.py gamma_model=flow_matching
type: flow_matching
hidden_sizes: [128, 128]    # the flow preset's size: comparable cost per sample
num_steps: 4              # ODE steps per sample: the speed/quality knob (midpoint: 2 evals each;
                          # benchmarks/speed/flow_matching.py: 4 steps 0.05 std error, 8 steps 0.016)
method: midpoint          # euler | midpoint
delta: true
objective: td2_cfm        # td2_cfm | td_cfm | td_cfm_c
batch_size: 256
num_samples: 1
sigma: 0.1
lr: 1.0e-3
tau: 0.005
burn_in_model_gamma: 0.5
burn_in_steps: 1000
ramp_steps: 1000
