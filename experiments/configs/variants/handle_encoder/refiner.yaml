# Two rounds of per-handle corrections read from each handle's neighbourhood (LocalHandleRefiner, beyond the
# paper). Its effect: docs/experiments/ladder.md, docs/experiments/handle-encoder-one-change-at-a-time.md
network:
  handle_encoder:
    wrappers:
      refiner:
        rounds: 2
        widths: [64, 128]
