# The plain MLP baseline (bevtraj.baselines.mlp) on the demo world: `bevtraj train mlp`.
# The sanity row of every table: what a practitioner tries first, trained well (batch 32, AdamW
# 1e-3, many cheap steps) on exactly the windows BEVTraj sees.
extends: demo
architecture: mlp
data:
  batch_size: 32
optim:
  lr: 1.0e-3
  final_lr: 5.0e-5
  warmup_steps: 50
  schedule_steps: 3000
train:
  max_steps: 3000
  val_every_n_steps: 250
  name: mlp
