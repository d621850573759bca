# Table A.1's optimiser settings exactly (lr 2e-4, 40 epochs): 3.9 px test RMSE on the default set
# (docs/results/digits.md); one_digit.yaml reaches 0.72 px with lr 1e-3 and 150 epochs.
# Digit writing from one clean image (Sec. 3.5.2, Table A.1): deep ProDMP, Bayesian aggregation,
# full-covariance Gaussian over [x0, y0, 2 x (25 weights + goal)], pairwise-time NLL (45 pairs per batch).
base: noisy_digit.yaml
name: one_digit_prodmp_table_a1
data:
  observation: images
  obs_counts: [1]
train:
  lr: 0.0002
