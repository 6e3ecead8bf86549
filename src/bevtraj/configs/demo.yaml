# What `bevtraj demo` trains: the tiny BEVTraj on the embedded world, for a fixed number of optimizer
# steps (never a wall-clock budget: the same seed gives the same table on the same kind of CPU).
# The demo trains this twice, BEVTraj (LiDAR + cameras; the sensor encoder pre-trained on map
# segmentation and kept fixed) and the trajectory-only variant (model.use_bev=false), with the same
# recipe, plus the plain MLP of mlp.yaml and the HD-map baseline of hdmap.yaml (the runs without
# sensors train in a second process beside the sensor lane, one thread each). 1,700 steps: sized to
# the 15 minutes on two idle CPU cores; with the demo's pre-training plan they keep BEVTraj ahead of
# the MLP on both seeds measured (docs/training.md, "The pre-training recipe").
extends: tiny
data:
  root: demo_out/world
  options:
    num_scenes: {train: 80, val: 24, test: 0}
    config: demo            # the world's cheap-sensor preset
    workers: 2
  batch_size: 16
  group_by_frame: true      # a batch holds all targets of ~4 sensor frames: each BEV is computed once
  cache_size: 128           # the whole demo world stays decoded in memory
  memoize_samples: true     # and every window is built once, not once per epoch
  max_val_samples: 192      # the learning-curve validation; the demo scores the whole split
optim:
  lr: 1.0e-3
  final_lr: 5.0e-5
  warmup_steps: 30
  schedule_steps: 1700
train:
  max_epochs: -1
  max_steps: 1700
  val_every_n_steps: 170    # ten points on the learning curve, the last at the last step
  num_sanity_val_steps: 0
  log_every_n_steps: 10
  out_dir: demo_out/runs
  name: bevtraj
