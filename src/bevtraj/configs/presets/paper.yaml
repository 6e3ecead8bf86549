# The `paper` preset: BEVTraj's sizes as the paper gives them (Kong et al., Sec. III and IV-B) and
# its recipe with every CPU switch off (the dataclass defaults are these values; tested equal).
# `bevtraj train --print-config paper` shows every resolved field.
model:
  d_model: 256                # D
  num_modes: 10               # K
  future_steps: 60            # T: 6 s at 10 Hz
  bev_channels: 512           # C of the BEV feature map (the sensor encoder's out_channels)
  bev_size: 128               # 128 x 128 cells over +-51.2 m
  encoder:
    pre_encoder_layers: 2     # temporal + social layer pairs
    bda: {num_queries: 256, num_layers: 3, num_heads: 8, num_points: 6}
    local_layers: 6
    local_k: 7
  decoder:
    sgcp_layers: 2
    sgcp_bda: {num_queries: 256}
    num_refine_layers: 5      # ITR layers
    anchor: none
    cumulative: false
    steps_per_token: 1
  loss:
    recipe: paper
sensor:
  bev_size: 128
  out_channels: 512
