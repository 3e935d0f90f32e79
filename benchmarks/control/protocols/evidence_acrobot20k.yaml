# docs/results/control.md, "Acrobot, 20,000 steps": SAC's Acrobot curve still climbs at
# 10,000 steps and levels off before 20,000 (docs/results/control/evidence_acrobot20k/).
description: the evidence protocol on Acrobot with 20,000 steps, fresh runs
base: evidence
# the methods of the 10,000-step sweep extended, not the ones it gained later
methods: [sac, mve, gmve]
wall_runs: {}
envs: [acrobot]
frames: 20000
