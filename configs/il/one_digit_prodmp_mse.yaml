# Ablation: deep ProDMP with a mean-only decoder trained with MSE (NN-DMP with the closed-form layer; the
# speed comparison of Sec. 3.5.2 uses this against one_digit_nn_dmp.yaml).
name: one_digit_prodmp_mse
data: {path: datasets/mnist/data, observation: images}
model:
  mp: {kind: prodmp}
  loss: mse
  full_cov: false
train: {epochs: 50, batch_size: 128, lr: 1.5e-3, warmup_epochs: 1, decay_epochs: 50, final_lr_fraction: 0.01,
        threads: 1}  # the recipe of one_digit.yaml
