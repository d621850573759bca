# Baseline for three-step writing (Fig. 3.8): the ProMP layer has no initial-condition terms, so each replan
# switches to the new prediction and the executed trajectory can jump at 25 % and 50 %.
name: three_step_digit_promp
data:
  path: datasets/mnist/data
  observation: noisy_images
  obs_counts: [1, 2, 3]
  replan_fractions: [0.0, 0.25, 0.5]
  labels: [2, 3]
model:
  mp: {kind: promp}
  aggregator: bayesian
  loss: pairwise_nll
train:
  epochs: 40
