# lambda_ind and lambda_d 10 instead of the paper's 100 (lambda_2 = lambda_3 as in the paper) and the handle
# weights w_k of D_output starting at 0.1. Its effect: docs/experiments/ladder.md
losses:
  lambda_ind: 10.0
  lambda_d: 10.0
  handle_weight_init: 0.1
