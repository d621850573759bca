# Baseline CNMP (Table A.1): mean aggregation, decoder (z, t) -> per-step mean and std, per-step NLL.
base: one_digit.yaml
name: one_digit_cnmp
model:
  type: cnmp
  aggregator: mean
