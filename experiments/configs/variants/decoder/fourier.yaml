# The decoder MLP reads 4 octaves of sin/cos features of the query point beside it (the paper: the point alone).
# Its effect: docs/experiments/ladder.md, docs/experiments/reconstruction-one-change-at-a-time.md
network:
  decoder:
    inputs:
      fourier:
        bands: 4
