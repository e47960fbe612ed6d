# For tests: the paper's method at sizes that train in seconds.
defaults:
  - presets/paper
data:
  n_shapes: 12
  n_uniform: 2048
  n_near: 2048
  n_surface: 512
  uniform_per_item: 512
  near_per_item: 512
  surface_per_item: 128
  workers: 0
network:
  canonicalizer:
    points: 128
    embed_widths: [16, 32, 64]
    encoder_widths: [64, 32, 32]
    decoder_widths: [64, 128]
  handle_encoder:
    embed_widths: [16, 32, 64]
    head_widths: [64, 32]
  style_encoder:
    embed_widths: [16, 32, 64]
    head_widths: [64, 32]
    style_dim: 16
    residual_dim: 8
  decoder:
    width: 96
    depth: 4
    skip_layers: [2]
losses:
  ind:
    points: 256
canonicalizer:
  max_epochs: 2
  batch_size: 4
  check_val_every_n_epoch: 1
  optim:
    lr_drop_epoch: null
handle_encoder:
  max_epochs: 2
  batch_size: 4
  check_val_every_n_epoch: 1
  optim:
    lr_drop_epoch: null
autoencoder:
  max_epochs: 2
  batch_size: 4
  check_val_every_n_epoch: 1
  optim:
    lr_drop_epoch: null
callbacks:
  mesh_every_n_epochs: 1
  mesh_resolution: 24
  projection_every_n_epochs: 1
  n_mesh_shapes: 1
  n_projection_shapes: 2
  n_segmentation_shapes: 1
  segmentation_shifts: 8
evaluation:
  n_shapes: 2
  surface_points: 2000
  mesh_resolution: 24
  n_noise_trials: 2
  encoder_response_shapes: 1
  n_edit_trials: 2
  segmentation_shapes: 1
  segmentation_shifts: 8
  cov_a: 2
  cov_variations: 2
  cov_b: 3
  cov_mesh_resolution: 24
  cov_rescale_points: 2000
  cov_rescale_pairs: 1
  uniqueness_group: 2
  uniqueness_shifts: 2
  segmentation_points: 128
  ablation_shapes: 2
  ablation_directions: 1
  ablation_topology_shapes: 1
  saved_reconstructions: 2
trainer:
  accelerator: cpu
  devices: 1
  log_every_n_steps: 1
  enable_progress_bar: false
logger:
  mode: disabled
