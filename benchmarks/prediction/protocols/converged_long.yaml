# docs/results/prediction.md, "the same, twice the update cap": the 2-step field is still
# improving at 10,000 updates on Pendulum (docs/results/archive/prediction_converged/round4/).
description: >-
  the converged protocol on Pendulum for the 2-step 256 x 3 field with a 20,000-update cap
  and the 10,000-update run's discount schedule, without the floor (the converged run has it)
base: converged
envs: [pendulum]
models: [fm_td2@w256x3m2s20k]
floor: false
gammas: [0.99]
compose_from: null
save_models: false
