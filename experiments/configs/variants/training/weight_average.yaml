# The autoencoder's weights averaged over the steps after the lr drop (the paper keeps the last weights). Its
# effect: docs/experiments/ladder.md
autoencoder:
  ema_decay: 0.995
  ema_start_step: 1000
