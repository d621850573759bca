# Baseline CNMP (Table A.1): mean aggregation, decoder (z, t) -> per-step mean and std, per-step NLL.
name: one_digit_cnmp
data: {path: datasets/mnist/data, observation: images}
model:
  type: cnmp
  aggregator: mean
train: {epochs: 50, batch_size: 128, lr: 1.5e-3, warmup_epochs: 1, decay_epochs: 50, final_lr_fraction: 0.01,
        threads: 1}  # the recipe of one_digit.yaml
