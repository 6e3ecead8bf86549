# The `tiny` preset: BEVTraj sized to train on 2 CPU cores in minutes, and the recipe the CPU
# measurements support (docs/training.md, benchmarks/recipe_ablation.py). Values not listed here
# are the paper's (presets/paper.yaml). `bevtraj train --print-config tiny` shows every resolved size;
# the copies of d_model and of the BEV grid inside the nested configs follow their owners
# (bevtraj.train.derived.FOLLOWERS) and are not set here.
model:
  d_model: 64
  num_modes: 6                # K
  bev_channels: 4             # the label raster's classes (BEVClass); the sensor encoder's out_channels wins
  bev_size: 64
  bev_norm_groups: 8
  normalize: true             # inputs in units of 10 m / 5 m, decoder outputs in 10 m
  top_mode: expected_fde      # the mode of least expected end-point error is reported first
  encoder:
    pre_encoder_heads: 4
    pre_encoder_ffn_dim: 128
    pre_encoder_layers: 1     # one temporal + social layer pair
    bda: {num_queries: 32, num_layers: 1, num_heads: 4, num_points: 4, ffn_dim: 128, dropout: 0.0}
    local_layers: 1
    local_heads: 4
    local_ffn_dim: 128
    dropout: 0.0
  decoder:
    num_heads: 4
    ffn_dim: 128
    dropout: 0.0
    num_points: 4
    history_step_dim: 16
    sgcp_layers: 1
    sgcp_bda: {num_queries: 32, num_layers: 1, num_heads: 4, num_points: 4, ffn_dim: 128, dropout: 0.0}
    num_refine_layers: 2
    bottleneck_dim: 8
    cls_step_dim: 4
    anchor: goal              # ITP means are offsets from a path that ends at goal k
    cumulative: true          # per-step displacements, summed
    steps_per_token: 5        # one query token per 5 future steps (the real 2 Hz points)
    goal_offset: speed        # goal offsets partly relative to |v| H: no mode behind a standing target
  loss:                       # measured at the demo budget (docs/training.md)
    mode_target: posterior    # the paper's; `best` measured worse on sim-7 with the expected_fde top mode
    goal_loss: smooth_l1
    kl_weight: 30.0
sensor:
  bev_size: 64
  out_channels: 32
  fuser_channels: 32
  neck_channels: [32, 64]
  neck_layers: [1, 1]
  neck_strides: [1, 2]
  neck_upsample_channels: [16, 16]
  lidar:
    pillar_factor: 1
    pillar_channels: 16
    backbone_channels: [16, 32]
    backbone_layers: [1, 1]
    backbone_strides: [1, 2]
    upsample_channels: [16, 16]
  camera:
    image_height: 64
    image_width: 112
    backbone_channels: [8, 16, 32, 32]
    backbone_blocks: [1, 1, 1, 1]
    feature_channels: 32
    depth_min: 1.0
    depth_max: 52.0
    depth_step: 3.0
    bev_channels: 16
    bev_factor: 1
