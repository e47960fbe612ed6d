# The decoder reads the handles through a learned prior over the collection's handle sets (a denoiser trained on
# them, beyond the paper): an implausible handle set is drawn as the nearest plausible shape, so the paper's
# projection removes what the collection does not hold and carries a one-sided edit where the collection does.
# Its effect: docs/experiments/ladder.md
network:
  prior:
    widths: [128, 128]
losses:
  lambda_prior: 100.0
  prior_noise: 0.05
