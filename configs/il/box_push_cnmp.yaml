# Box pushing, CNMP baseline of Table 3.2: the same observations (mean aggregation, as CNMPs aggregate), a
# decoder (z, t / 0.5 s) -> per-step mean and std of the x-y command over the next 0.5 s; no initial
# conditions, so every replan jumps, and samples are independent per step.
base: box_push.yaml
name: box_push_cnmp
model:
  type: cnmp
  mp:
    init: predicted
  aggregator: mean
  chol_hidden: [256, 256, 256, 256]
  noise_var: 0.01
