# Baseline: the ProDMP layer replaced by a ProMP layer (25 RBFs per DoF), pairwise-time NLL.
name: one_digit_promp
data: {path: datasets/mnist/data, observation: images}
model:
  mp: {kind: promp}
  loss: pairwise_nll
train: {epochs: 150}
