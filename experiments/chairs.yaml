# Procedural chairs, cpu preset: `make train-chairs` (or `shape-edit train experiments/chairs.yaml key=value ...`).
name: chairs
preset: cpu
data:
  source: procedural
  family: chairs
losses:
  # Chairs need more of L_ind than airplanes: at the preset's 10 their base re-encoding error rose to 0.26
  # of a shift (0.19 at 100) and edit kept fell below 0.6. The paper's weight is 100: with preset=paper,
  # add losses.lambda_ind=100.
  lambda_ind: 30.0
  # L_ind's style term off on chairs: with it (trained through the decoder) Chamfer x100 7.34 and leg IoU
  # 0.27, without it 6.38 and 0.36 (docs/experiments/style-collapse.md, "Keeping the style alive"); the handle term alone keeps the edits.
  ind_style_weight: 0.0
