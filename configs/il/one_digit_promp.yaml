# Baseline: the ProDMP layer replaced by a ProMP layer (25 RBFs per DoF), pairwise-time NLL.
name: one_digit_promp
data: {path: datasets/mnist/data, observation: images}
model:
  mp: {kind: promp}
  loss: pairwise_nll
train: {epochs: 50, batch_size: 128, lr: 1.5e-3, warmup_epochs: 1, decay_epochs: 50, final_lr_fraction: 0.01,
        threads: 1}  # the recipe of one_digit.yaml
