# Box pushing, CNMP baseline of Table 3.2: the same observations (mean aggregation, as CNMPs aggregate), a
# decoder (z, t / 0.5 s) -> per-step mean and std of the x-y command over the next 0.5 s; no initial
# conditions, so every replan jumps, and samples are independent per step.
name: box_push_cnmp
data:
  path: datasets/box_push/data
  observation_keys: [obs/box_pos, obs/box_quat, obs/ee_pos, obs/ee_vel]
  history_steps: 5
  target: [operator/command]
  target_vel: [operator/command_vel]
  horizon_steps: 25
model:
  type: cnmp
  encoder: vector
  mp: {num_dof: 2, tau: 0.5}
  aggregator: mean
  latent_dim: 128
  encoder_hidden: [128, 128, 128]
  mean_hidden: [128, 128, 128]
  dropout: 0.0
train:
  epochs: 30
  batch_size: 512
  lr: 1.0e-3
  seed: 1234
closed_loop:
  space: xy
  replan_every: 25
  modes: [mean, sample]
  rollouts: 100
