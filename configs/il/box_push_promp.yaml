# Box pushing, ProMP baseline of Table 3.2: the ProDMP config's network with a ProMP layer (25 bases per DoF
# over the segment's 0.5 s), which has no initial-condition terms, so every replan jumps to the new prediction.
name: box_push_promp
data:
  path: datasets/box_push/data
  observation_keys: [obs/box_pos, obs/box_quat, obs/ee_pos, obs/ee_vel]
  history_steps: 5
  target: [operator/command]
  target_vel: [operator/command_vel]
  horizon_steps: 25
model:
  type: mp
  encoder: vector
  mp: {kind: promp, num_dof: 2, num_basis: 25, tau: 0.5, basis_width: 2.0, init: predicted}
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
  epochs: 30
  batch_size: 512
  lr: 1.0e-3
  seed: 1234
closed_loop:
  space: xy
  replan_every: 25
  modes: [mean, sample]
  rollouts: 100
