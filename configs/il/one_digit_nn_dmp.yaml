# Baseline NN-DMP (Table A.1): the same network predicts DMP start, weights and goals (54 values), the DMP is
# integrated numerically (explicit Euler on the 100 Hz grid), loss MSE of the trajectory.
name: one_digit_nn_dmp
data: {path: datasets/mnist/data, observation: images}
model:
  mp: {kind: dmp, dmp_method: euler}
  loss: mse
  full_cov: false
train: {epochs: 50, batch_size: 128, lr: 1.5e-3, warmup_epochs: 1, decay_epochs: 50, final_lr_fraction: 0.01,
        threads: 1}  # the recipe of one_digit.yaml
