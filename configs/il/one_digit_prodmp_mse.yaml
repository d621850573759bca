# Ablation: deep ProDMP with a mean-only decoder trained with MSE (NN-DMP with the closed-form layer; the
# speed comparison of Sec. 3.5.2 uses this against one_digit_nn_dmp.yaml).
base: one_digit.yaml
name: one_digit_prodmp_mse
model:
  loss: mse
  full_cov: false
