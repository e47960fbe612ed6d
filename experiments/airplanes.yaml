# Procedural airplanes, cpu preset: `make train-airplanes` (or `shape-edit train experiments/airplanes.yaml key=value ...`).
name: airplanes
preset: cpu
data:
  source: procedural
  family: airplanes
  rare_share: 0.06  # a tail of one-off airplanes, each far from the rest (docs/experiments/rare-airplanes.md)
