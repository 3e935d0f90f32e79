# Tiny networks, budgets and sample sets, and a policy of its own: seconds, for the tests.
description: the spline flow and the GAN on Pendulum at gamma 0.5 and 0.9, 10 updates
envs: [pendulum]
gammas: [0.5, 0.9]
models: [flow_mle, gan]
floor: false
converge: false
steps: 10
starts: 2
val_starts: 2
eval_every: 4
samples: 32
policy_frames: 300
grid: 3
map_samples: 8
map_rollouts: 2
tiny: true
