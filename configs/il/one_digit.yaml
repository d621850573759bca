# Digit writing from one clean image (Sec. 3.5.2, Table A.1): deep ProDMP, Bayesian aggregation,
# full-covariance Gaussian over [x0, y0, 2 x (25 weights + goal)], pairwise-time NLL (45 pairs per batch).
name: one_digit_prodmp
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
train:  # the 10-minute recipe (docs/results/digits.md): 50 epochs of 110 iterations, warmup then cosine decay
  epochs: 50
  batch_size: 128  # 4x the updates of batch 512 for ~10 % more CPU per epoch
  lr: 1.5e-3  # the peak; Table A.1 has 2e-4 (one_digit_table_a1.yaml): 3.9 px after 40 epochs
  warmup_epochs: 1
  decay_epochs: 50  # cosine to lr * final_lr_fraction at the end of epoch 50 (a 24-epoch decay: 1.93 px)
  final_lr_fraction: 0.01
  threads: 1  # two threads on a loaded 2-core machine run several times slower
  weight_decay: 5.0e-5
  grad_clip: 20.0
  seed: 1234
