# Baseline for three-step writing (Fig. 3.8): CNMP predicts per-step Gaussians and ignores the executed
# state, so each replan switches to the new prediction and the executed trajectory can jump.
base: three_step_digit.yaml
name: three_step_digit_cnmp
model:
  type: cnmp
  aggregator: mean
