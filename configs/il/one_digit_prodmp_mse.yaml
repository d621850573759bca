# Ablation: deep ProDMP with a mean-only decoder trained with MSE (NN-DMP with the closed-form layer; the
# speed comparison of Sec. 3.5.2 uses this against one_digit_nn_dmp.yaml).
name: one_digit_prodmp_mse
data: {path: datasets/mnist/data, observation: images}
model:
  mp: {kind: prodmp}
  loss: mse
  full_cov: false
train: {epochs: 150}
