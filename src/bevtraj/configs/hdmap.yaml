# The learned HD-map baseline (bevtraj.baselines.hdmap) on the demo world: `bevtraj train hdmap`.
# A compact vector-map transformer (agent histories and map polylines as tokens, early fusion, K
# mode queries), trained winner-takes-all like the MLP on exactly the windows BEVTraj sees, with
# the map restricted to +-50 m around the ego (the paper's fair setting; hdmap.map_range_m=inf for
# the full map). Only this architecture makes the data carry vector-map crops. 500 steps of 32 is the
# demo's budget for it (about 3 minutes on one CPU core, in the demo's second lane).
extends: demo
architecture: hdmap
hdmap:
  map_range_m: 50.0
data:
  batch_size: 32
  group_by_frame: false     # no BEV to share between the windows of a frame
optim:
  lr: 1.0e-3
  final_lr: 5.0e-5
  warmup_steps: 50
  schedule_steps: 500
train:
  max_steps: 500
  val_every_n_steps: 125
  name: hdmap
