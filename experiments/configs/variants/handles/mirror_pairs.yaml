# Farthest point sampling in mirror pairs about x = 0 when the mean shape is mirror symmetric (beyond the paper's
# plain FPS). Its effect: docs/experiments/ladder.md
handles:
  mirror_tolerance: 0.1
