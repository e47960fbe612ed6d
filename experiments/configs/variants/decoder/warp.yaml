# The query points are warped into the reference handles' frame before the decoder MLP (beyond the paper): a
# moved handle moves the surface near it. The MLP still reads the handles. Its effect: docs/experiments/ladder.md
network:
  decoder:
    inputs:
      warp:
        sigma: 0.15
