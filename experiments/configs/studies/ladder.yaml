# The ladder from the faithful small preset to the cpu preset (docs/experiments/ladder.md): every row trains its
# stages for the same number of steps whatever its speed, so a switch that costs time does not lose steps, and
# evaluates with the same protocols (COV/MMD, the ablation probes and the segmentation left out to keep a row short).
canonicalizer:
  max_steps: 1000
  max_minutes: null
handle_encoder:
  max_steps: 600
  max_minutes: null
autoencoder:
  max_steps: 1200
  max_minutes: null
  milestones_time_fraction: null
  ema_start_step: 800
  optim:
    lr_drop_epoch: 800
    lr_drop_unit: step
evaluation:
  cov_a: 0
  ablation_shapes: 0
  ablation_topology_shapes: 0
  segmentation_shapes: 0
