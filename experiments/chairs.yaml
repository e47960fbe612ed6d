# Procedural chairs, cpu preset: `make train-chairs` (or `shape-edit train experiments/chairs.yaml key=value ...`).
# The cpu preset's chairs variant (experiments/configs/variants/collections/chairs-cpu.yaml) comes with the preset.
name: chairs
preset: cpu
data:
  source: procedural
  family: chairs
