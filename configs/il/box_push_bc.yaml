# Box pushing, per-step behaviour cloning of Table 3.2: an MLP from the current observation (box pose, rod
# tip position and velocity) to the next x-y command, MSE; replanned every control step (no distribution,
# so mean execution only).
name: box_push_bc
data:
  path: datasets/box_push/data
  observation_keys: [obs/box_pos, obs/box_quat, obs/ee_pos, obs/ee_vel]
  history_steps: 1
  target: [operator/command]
  target_vel: [operator/command_vel]
  horizon_steps: 1
model:
  type: bc
  encoder: vector
  mp: {num_dof: 2}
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
  replan_every: 1
  modes: [mean]
  rollouts: 100
