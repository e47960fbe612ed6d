# L_d asks the latent distances to be proportional to the input distances over the batch's pairs, leaving their
# scale free (the paper: equal). Its effect: docs/experiments/ladder.md, docs/experiments/style-collapse.md
losses:
  d_relative: true
