# The paper's numbers (Appendix A): the method at every value the paper gives, at the paper's sizes, for GPUs.
# The network, loss and optimiser values are the config dataclasses' defaults (docs/config.md); this file holds
# the data sizes, stage lengths (epochs as in Appendix A: lr drop at 500, ~1000+ epochs) and protocol sizes.
data:
  n_shapes: 2048
  uniform_per_item: 16384
  near_per_item: 16384
  surface_per_item: 2048
canonicalizer:
  max_epochs: 1000
  batch_size: 16
  check_val_every_n_epoch: 20
  optim:
    weight_decay: 0.0  # "no weight decay on the canonicalizer"
handle_encoder:
  max_epochs: 500
  batch_size: 16
  check_val_every_n_epoch: 20
autoencoder:
  max_epochs: 1500
  batch_size: 16
  check_val_every_n_epoch: 20
callbacks:
  mesh_every_n_epochs: 100
  mesh_resolution: 200
  projection_every_n_epochs: 50
  segmentation_shifts: 1024
evaluation:
  n_shapes: 100
  mesh_resolution: 200
  n_noise_trials: 1000
  n_edit_trials: 100
  segmentation_shifts: 1024
  segmentation_shapes: 32
  uniqueness_group: 100
  cov_a: 500
  cov_b: null
  cov_mesh_resolution: 200
  cov_rescale_points: 100000
  cov_rescale_pairs: 10
  segmentation_points: 4096
  ablation_shapes: 32
  ablation_directions: 4
  encoder_response_shapes: 32
  saved_reconstructions: 8
trainer:
  accelerator: auto
  devices: auto
  precision: 32-true
