# The handles reach the decoder only through the warp, not as MLP input (beyond the paper; on its own it turns the
# warp on at its default width). Under it "surface follows handle" holds by construction. Its effect:
# docs/experiments/ladder.md
network:
  decoder:
    inputs:
      warp:
        handle_input: false
