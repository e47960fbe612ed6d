# L_ind decodes and re-encodes 512 of the uniform samples, its targets encoded from the true SDF at the same 512
# (the paper: all of them). Its effect: docs/experiments/ladder.md
losses:
  ind:
    points: 512
    matched_targets: true
