# Box pushing, "ProDMP without replanning" of Table 3.2: one prediction at t = 0 from the first observations
# (the box pose and the resting rod tip), a ProDMP over the whole 3 s (25 bases per DoF, tau 3 s), executed
# open loop. One sample per demo (the episode start), so many more epochs than the segment configs.
name: box_push_noreplan
data:
  path: datasets/box_push/data
  observation_keys: [obs/box_pos, obs/box_quat, obs/ee_pos, obs/ee_vel]
  history_steps: 5
  target: [operator/command]
  target_vel: [operator/command_vel]
  horizon_steps: 150
  segment_stride: 150
  normalization_samples: 2000
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 2, num_basis: 25, tau: 3.0, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: given}
  aggregator: bayesian
  loss: pairwise_nll
  full_cov: true
  latent_dim: 128
  encoder_hidden: [128, 128, 128]
  mean_hidden: [128, 128, 128]
  chol_hidden: [256, 256, 256]
  dropout: 0.0
  noise_var: 1.0e-8
train:
  epochs: 600
  batch_size: 512
  lr: 1.0e-3
  seed: 1234
closed_loop:
  space: xy
  replan_every: 150
  modes: [mean, sample]
  rollouts: 100
