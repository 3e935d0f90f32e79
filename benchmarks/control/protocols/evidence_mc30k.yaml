# docs/results/control.md, "MountainCar, 30,000 steps": no method leaves the valley in
# 10,000 steps (docs/results/control/evidence_mc30k/ holds the runs).
description: >-
  the evidence protocol on MountainCar with 30,000 steps; finished 10,000-step runs in the
  output folder are extended from their last checkpoint
base: evidence
# the methods of the 10,000-step sweep extended, not the ones it gained later
methods: [sac, mve, gmve]
wall_runs: {}
envs: [mountaincar]
frames: 30000
