# CPU-sized BEVTraj (D = 64, K = 6, BEV 64 x 64, fused LiDAR + camera encoder) on the embedded world.
# Trains in minutes on two CPU cores; `bevtraj train tiny train.max_epochs=2` to try it.
preset: tiny
data:
  source: sim
  root: null            # sim: the world's cache folder (null: the source's default)
  batch_size: 8
  num_workers: 0
  max_agents: 16        # the target and its 15 nearest agents (the paper: 32)
optim:
  lr: 1.0e-3            # a small model from scratch: 10x the paper's rate
  final_lr: 5.0e-5
  weight_decay: 0.01
  warmup_epochs: 1
  schedule_epochs: 10
  grad_clip: 5.0
train:
  max_epochs: 10
  accelerator: cpu
  devices: "1"
  precision: 32-true
  log_every_n_steps: 10
  out_dir: runs
  name: tiny
