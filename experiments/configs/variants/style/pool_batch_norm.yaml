# The style encoder's pooled embedding batch-normalised, its statistics recomputed for the weights measured and
# saved (the paper uses no normalisation). Its effect: docs/experiments/ladder.md,
# docs/experiments/style-collapse.md, docs/experiments/batch-norm-statistics.md
network:
  style_encoder:
    pool_batch_norm: true
autoencoder:
  refresh_batch_norm: true
