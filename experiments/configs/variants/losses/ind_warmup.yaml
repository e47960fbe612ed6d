# L_ind and L_d off for the first 400 steps, then ramped in over 200 (the paper: from the start). Its effect:
# docs/experiments/ladder.md
losses:
  warmup_steps: 400
  ramp_steps: 200
