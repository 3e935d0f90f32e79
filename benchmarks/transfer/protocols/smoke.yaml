# Tiny everything (the prediction benchmark's smoke protocol underneath): seconds, for tests.
description: Pendulum at gamma 0.5, 3 held-out rewards, tiny models and critics
base: heldout
envs: [pendulum]
gammas: [0.5]
prediction_protocol: smoke
num_goals: 3
model_samples: 16
eval_repeats: 1
ks: [1, 4]
critic_hidden: "16"
critic_batch: 32
critic_max_updates: 50
critic_chunk: 2
# none of the heldout protocol's extra models and composition (the tests add them)
extra_models: ""
compose_from: null
compose_methods: ""
