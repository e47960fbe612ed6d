# The handles reach the decoder only through the warp, not as MLP input (beyond the paper). Under it "surface
# follows handle" holds by construction. Its effect: docs/experiments/ladder.md
network:
  decoder_handle_input: false
