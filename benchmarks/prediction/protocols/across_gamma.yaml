# docs/results/prediction.md, "Across gamma, 1,500 updates": how error grows with gamma at a
# fixed budget (docs/results/prediction/); superseded for gamma = 0.99 by the converged
# protocol. Earlier commands that relied on the script's defaults name this protocol.
description: >-
  the spline flow (density and mle objectives), the GAN and flow matching at gamma in 0.5,
  0.9, 0.95, 0.99 on Pendulum and Acrobot, 1,500 updates each, 8 starts
results: docs/results/prediction.md
envs: [pendulum, acrobot]
gammas: [0.5, 0.9, 0.95, 0.99]
models: [flow_density, flow_mle, gan, fm_td2]
floor: false
# tau = 0.05, ten times the paper's 0.005: at gamma = 0.9 and 1,500 updates it took the
# spline flow's Pendulum EMD from 1.34 to 0.97 (docs/ablations.md)
steps: 1500
tau: 0.05
converge: false
starts: 8
val_starts: 8
samples: 512
policy_frames: 6000
