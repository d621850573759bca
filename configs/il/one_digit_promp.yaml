# Baseline: the ProDMP layer replaced by a ProMP layer (25 RBFs per DoF), pairwise-time NLL.
base: one_digit.yaml
name: one_digit_promp
model:
  mp:
    kind: promp
