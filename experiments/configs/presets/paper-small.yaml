# The paper's method with only its sizes changed (widths, sample counts, batches, stage lengths as time caps,
# protocol sizes), so that the whole pipeline trains in about 30 minutes on 2 CPU cores: the baseline every
# departure of the cpu preset is measured against (docs/experiments/ladder.md). tests/experiments/test_presets.py
# fails when this file sets a key outside the sizes.
defaults:
  - presets/paper
data:
  n_shapes: 448
  uniform_per_item: 2048
  near_per_item: 2048
  surface_per_item: 512
network:
  canonicalizer:
    points: 512
    embed_widths: [32, 64, 256]
    encoder_widths: [256, 128, 128]
    decoder_widths: [128, 256]
  handle_encoder:
    embed_widths: [32, 64, 256]
    head_widths: [256, 128]
  style_encoder:
    embed_widths: [32, 64, 256]
    head_widths: [256, 128]
    style_dim: 64
    residual_dim: 32
  decoder:
    width: 160
    depth: 6
    skip_layers: [3]  # the paper's skip at the 5th of 8 layers, scaled to 6
canonicalizer:
  max_epochs: 400
  max_minutes: 3.0
  batch_size: 32
  check_val_every_n_epoch: 20
  optim:
    lr_drop_epoch: null  # the paper's drop at epoch 500 lies beyond a 3-minute stage
handle_encoder:
  max_epochs: 200
  max_minutes: 5.0
  batch_size: 32
  check_val_every_n_epoch: 20
  optim:
    lr_drop_epoch: null
autoencoder:
  max_epochs: 1000
  max_steps: 3000
  max_minutes: 13.0
  batch_size: 16
  check_val_every_n_epoch: 25
  # The paper drops the lr a third to a half of the way through training: here at step 1000, or at half the
  # stage's minutes on a machine too slow to get there.
  optim:
    lr_drop_epoch: 1000
    lr_drop_unit: step
  milestones_time_fraction: 0.5
callbacks:
  mesh_every_n_epochs: 50
  mesh_resolution: 80
  projection_every_n_epochs: 25
  segmentation_shifts: 64
  n_segmentation_shapes: 2
evaluation:
  n_shapes: 16
  mesh_resolution: 128
  n_noise_trials: 50
  n_edit_trials: 32
  segmentation_shifts: 256
  segmentation_shapes: 4
  uniqueness_group: 32
  uniqueness_paired_draws: true
  cov_a: 4
  cov_b: 32
  cov_mesh_resolution: 64
  cov_rescale_points: 30000
  cov_rescale_pairs: 3
  segmentation_points: 1024
  ablation_shapes: 4
  ablation_directions: 1
  encoder_response_shapes: 8
  saved_reconstructions: 4
trainer:
  accelerator: cpu
  devices: 1
  precision: auto  # bf16-mixed where the CPU multiplies bf16 in hardware (AVX512-BF16, AMX), else fp32
  num_threads: 2
