# The learned HD-map baseline (bevtraj.baselines.hdmap) on the demo world: `bevtraj train hdmap`.
# A compact vector-map transformer (agent histories and map polylines as tokens, early fusion, K
# mode queries), trained winner-takes-all like the MLP on exactly the windows BEVTraj sees, with
# the map restricted to +-50 m around the ego (the paper's fair setting; hdmap.map_range_m=inf for
# the full map). Only this architecture makes the data carry vector-map crops.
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
  schedule_steps: 1500
train:
  max_steps: 1500
  val_every_n_steps: 250
  name: hdmap
