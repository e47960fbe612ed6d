# L_ind trains the decoder only (the style encoder's side detached; the paper trains both encoders through it).
# Its effect: docs/experiments/ladder.md, docs/experiments/style-collapse.md
losses:
  ind:
    strategy: decoder_only
