# One to three noisy views aggregated (Sec. 3.5.2, Fig. 3.7, Table A.2): the loss averages the predictions
# from the first one, two and three views (views shuffled per sample and batch).
name: noisy_digit_prodmp
data:
  path: datasets/mnist/data
  observation: noisy_images
  obs_counts: [1, 2, 3]
model:
  mp: {kind: prodmp}
  aggregator: bayesian
  loss: pairwise_nll
train:
  epochs: 40
