# Baseline for three-step writing (Fig. 3.8): CNMP predicts per-step Gaussians and ignores the executed
# state, so each replan switches to the new prediction and the executed trajectory can jump.
name: three_step_digit_cnmp
data:
  path: datasets/mnist/data
  observation: noisy_images
  obs_counts: [1, 2, 3]
  replan_fractions: [0.0, 0.25, 0.5]
  labels: [2, 3]
model:
  type: cnmp
  aggregator: mean
train:
  epochs: 40
