# The paper's model and recipe (Kong et al., Sec. IV-B). `preset: paper` takes the model and
# sensor-encoder sizes from presets/paper.yaml (D = 256, K = 10, BEV 512 x 128 x 128); the recipe is
# AdamW (wd 0.01), lr 0 -> 1e-4 over 3 epochs then cosine to 5e-6 at epoch 15, batch 8 on 4 GPUs.
# Dataset-specific files (nuscenes.yaml, av2.yaml) extend this one.
preset: paper
data:
  batch_size: 2         # per GPU: 2 x 4 GPUs = the paper's batch of 8
  num_workers: 8
optim:
  lr: 1.0e-4
  final_lr: 5.0e-6
  weight_decay: 0.01
  warmup_epochs: 3
  schedule_epochs: 15
  grad_clip: 5.0        # the authors' gradient_clip_val
train:
  max_epochs: 15
  accelerator: auto
  devices: auto
  strategy: auto        # DDP across all visible GPUs (and nodes with train.num_nodes)
  sync_batchnorm: true  # per-GPU batches of 2: the sensor encoder's BatchNorms need the sync
  precision: 32-true
  log_every_n_steps: 50
  checkpoint_every_n_steps: 2000
  out_dir: runs
  name: paper
