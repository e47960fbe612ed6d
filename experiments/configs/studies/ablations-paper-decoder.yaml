# `make ablations-paper-decoder`: the same study on the paper's decoder (the MLP reads the handles, no warp), 800
# steps per run with the lr drop and the weight average from step 600 (docs/experiments/ablations-paper-decoder.md).
defaults:
  - studies/ablations-airplanes
name: airplanes-paper_decoder
network:
  decoder:
    inputs:
      warp: null
autoencoder:
  max_steps: 800
  ema_start_step: 600
  optim:
    lr_drop_epoch: 600
evaluation:
  uniqueness_group: 0
