# Chairs under the cpu preset: more of L_ind, without its style term, and a 26-minute autoencoder (the legs grow
# with steps). Its effect: docs/experiments/train-chairs-cpu.md
losses:
  lambda_ind: 30.0
  ind:
    style_weight: 0.0
autoencoder:
  max_minutes: 26.0
