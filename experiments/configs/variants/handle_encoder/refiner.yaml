# Two rounds of per-handle corrections read from each handle's neighbourhood (LocalHandleRefiner, beyond the
# paper). Its effect: docs/experiments/ladder.md, docs/experiments/handle-encoder-one-change-at-a-time.md
network:
  handle_refine_rounds: 2
  handle_refine_widths: [64, 128]
