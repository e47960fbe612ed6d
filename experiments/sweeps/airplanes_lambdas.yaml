# Loss-weight sweep on procedural airplanes (cpu preset), in W&B's sweep format.
#   local, offline:  shape-edit sweep experiments/sweeps/airplanes_lambdas.yaml      (or `make sweep-airplanes`)
#   online:          wandb sweep experiments/sweeps/airplanes_lambdas.yaml && wandb agent <entity/project/id>
# Stages 1-4 (prepare .. handle encoder) do not depend on the lambdas: they are trained once in the base run
# runs/airplanes-lambdas-base and shared by every trial. Each trial trains a shortened autoencoder (6 min) and
# runs a lighter evaluation; 4 trials + the base fit in about an hour on 2 cores.
name: airplanes-lambdas
description: lambda_d (Lipschitz-inspired L_d) x lambda_ind (independence L_ind) on procedural airplanes
program: experiments/cli.py
method: grid
metric:
  name: eval/recon_chamfer_x100
  goal: minimize
run_cap: 4
parameters:
  # The cpu preset leaves L_d out (it collapses the style, docs/experiments/style-collapse.md, "Keeping the style alive"); the sweep
  # is over its weight, so it switches it on.
  losses.use_d:
    value: true
  losses.lambda_d:
    values: [10.0, 100.0]
  losses.lambda_ind:
    values: [10.0, 100.0]
  autoencoder.max_minutes:
    value: 6.0
  autoencoder.max_steps:
    value: 1500
  evaluation.n_shapes:
    value: 16
  evaluation.cov_a:
    value: 4
  evaluation.segmentation_shapes:
    value: 4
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
