# Box pushing from teleop demos (Sec. 3.5.3, Table 3.2): at a replanning time t_b the model sees the box pose
# and the rod tip's position and velocity at the last 5 steps (0.1 s at 50 Hz), each one observation of the
# Bayesian aggregation with its time stamp, and predicts the operator's x-y command over the next 0.5 s
# (25 steps) as a ProDMP distribution starting from the command's current position and velocity.
name: box_push_prodmp
data:
  path: datasets/box_push/data
  observation_keys: [obs/box_pos, obs/box_quat, obs/ee_pos, obs/ee_vel]
  history_steps: 5
  target: [operator/command]
  target_vel: [operator/command_vel]
  horizon_steps: 25
  segment_stride: 1
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 2, num_basis: 25, tau: 0.5, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: given}
  aggregator: bayesian
  loss: pairwise_nll
  full_cov: true
  latent_dim: 128
  encoder_hidden: [128, 128, 128]
  mean_hidden: [128, 128, 128]
  chol_hidden: [256, 256, 256]
  dropout: 0.0
  noise_var: 1.0e-8  # (m^2): 0.1 mm, the trajectories are in metres
train:
  epochs: 30
  batch_size: 512
  lr: 1.0e-3
  seed: 1234
closed_loop:  # `mpil eval il`: replan every 0.5 s (6 segments over 3 s), mean and sample execution
  space: xy
  replan_every: 25
  modes: [mean, sample]
  rollouts: 100
