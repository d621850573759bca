# Baseline CNMP (Table A.1): mean aggregation, decoder (z, t) -> per-step mean and std, per-step NLL.
name: one_digit_cnmp
data: {path: datasets/mnist/data, observation: images}
model:
  type: cnmp
  aggregator: mean
train: {epochs: 150}
