# Canonical handles on each shape's own surface: the decoded clouds fitted to it, the handles snapped onto it
# (beyond the paper, whose handles are the canonicalizer's output points). Its effect: docs/experiments/ladder.md
handles:
  placement: surface
