# Table A.1's optimiser settings exactly (lr 2e-4, 40 epochs): 3.9 px test RMSE on the default set (docs/il.md);
# one_digit.yaml reaches 0.72 px with lr 1e-3 and 150 epochs.
# Digit writing from one clean image (Sec. 3.5.2, Table A.1): deep ProDMP, Bayesian aggregation,
# full-covariance Gaussian over [x0, y0, 2 x (25 weights + goal)], pairwise-time NLL (45 pairs per batch).
name: one_digit_prodmp_table_a1
data:
  path: datasets/mnist/data
  observation: images
  obs_counts: [1]
model:
  type: mp
  mp: {kind: prodmp, num_dof: 2, num_basis: 25, tau: 3.0, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: predicted}
  aggregator: bayesian
  loss: pairwise_nll
  full_cov: true
  num_points: 10
train:
  epochs: 40
  batch_size: 512
  lr: 2.0e-4
  weight_decay: 5.0e-5
  grad_clip: 20.0
  seed: 1234
