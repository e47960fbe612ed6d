# The decoder starts as a sphere's SDF with live activations (SAL/IGR initialisation; the paper names none).
# Its effect: docs/experiments/ladder.md, docs/experiments/decoder-init.md
network:
  decoder:
    init: geometric
