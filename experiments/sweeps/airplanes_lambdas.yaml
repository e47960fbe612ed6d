# The five loss weights of the cpu preset on procedural airplanes, one at a time, at 0.3x and 3x (and the preset
# itself, the first trial, every other trial's pair), in W&B's sweep format:
#   local, offline:  shape-edit sweep experiments/sweeps/airplanes_lambdas.yaml      (or `make sweep-airplanes`)
#   online:          wandb sweep experiments/sweeps/airplanes_lambdas.yaml && wandb agent <entity/project/id>
# Stages 1-4 do not depend on the lambdas: the base run trains them once and every trial shares them. Each trial
# trains the autoencoder for the same 1200 steps and runs the evaluation without COV/MMD, the ablation probes and
# the segmentation (the lambdas' effects are read on Chamfer and the latent measures; segmentation costs the most).
# Results: docs/experiments/sweep-airplanes.md
name: airplanes-lambdas
description: lambda_1..lambda_5 (L_rec, L_d, L_ind, L_rpen, L_spen) one at a time, x0.3 and x3 around the cpu preset
program: experiments/cli.py
method: grid
metric:
  name: eval/toward_shape_kept_mean
  goal: maximize
run_cap: 11
parameters:
  losses:
    values:
      - {}
      - {lambda_rec: 30.0}
      - {lambda_rec: 300.0}
      - {lambda_d: 3.0}
      - {lambda_d: 30.0}
      - {lambda_ind: 3.0}
      - {lambda_ind: 30.0}
      - {lambda_rpen: 0.3}
      - {lambda_rpen: 3.0}
      - {lambda_spen: 0.03}
      - {lambda_spen: 0.3}
  autoencoder.max_steps:
    value: 1200
  autoencoder.max_minutes:
    value: null
  autoencoder.milestones_time_fraction:
    value: null
  autoencoder.ema_start_step:
    value: 800
  autoencoder.optim.lr_drop_epoch:
    value: 800
  evaluation.cov_a:
    value: 0
  evaluation.ablation_shapes:
    value: 0
  evaluation.ablation_topology_shapes:
    value: 0
  evaluation.segmentation_shapes:
    value: 0
command:
  - ${env}
  - ${interpreter}
  - -m
  - experiments.cli
  - sweep
  - --trial
  - experiments/sweeps/airplanes_lambdas.yaml
  - experiments/airplanes.yaml
  - ${args_no_hyphens}
