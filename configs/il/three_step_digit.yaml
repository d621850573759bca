# Writing in three steps with replanning (Fig. 3.8, Table A.3): view 1 at 0 %, views 1-2 from the state at
# 25 %, views 1-3 from the state at 50 % of the motion; trained on a sub-dataset of similar digits.
name: three_step_digit_prodmp
data:
  path: datasets/mnist/data
  observation: noisy_images
  obs_counts: [1, 2, 3]
  replan_fractions: [0.0, 0.25, 0.5]
  labels: [2, 3]
model:
  mp: {kind: prodmp}
  aggregator: bayesian
  loss: pairwise_nll
train:
  epochs: 40
