# `make ablations-airplanes`: the cpu preset's complete loss and the paper's four ablations (no residual, no L_ind,
# no style penalty, no L_d), each run held to 1100 autoencoder steps whatever its speed, so the ablation that drops
# a costly loss does not win steps; more draws for each named failure's test (docs/experiments/ablations-airplanes.md).
name: airplanes-all_losses
shared_run: runs/airplanes
autoencoder:
  max_steps: 1100
  max_minutes: null
  milestones_time_fraction: null
evaluation:
  n_edit_trials: 128
  ablation_topology_shapes: 16
  ablation_topology_steps: 16
  ablation_swap_shapes: 16
  ablation_style_shapes: 45
