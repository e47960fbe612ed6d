# L_rec clamped at 0.1 on the near-surface samples only, one-sided (the paper clamps nothing). Its effect:
# docs/experiments/ladder.md
losses:
  clamp: 0.1
