# Picking with a shift in the TCP's task space: run H of docs/il.md (configs/il/pick_1s.yaml with 3 x 128 layers: 1 s
# horizon, replanning every 0.2 s, 500 demos) predicting the operator's x-y-z TCP command instead of the IK's 7
# joint targets. The closed loop sends each planned point through the operator's own IK (mink) and joint PD, and
# the gripper follows the env's scripted rule as in joint space. The dissertation plans in joint space; there H's
# mean plans stop ~1.3 cm above the cube, just outside the gripper rule's 1 cm gate, until the layers are 3 x 512
# (configs/il/pick_1s.yaml); in the task space 3 x 256 suffice (docs/il.md).
# Wider, longer than H: 3 x 256 hidden layers for the encoder and the mean decoder, 80 epochs (with H's 128s and 40
# epochs 58-68 % / 56-66 %; docs/il.md has the steps between).
name: pick_prodmp_1s_xyz
data:
  path: datasets/pick500/data
  observation_keys: [obs/joint_pos, obs/ee_pos, obs/object_pos, "obs/state[14:16]"]
  history_steps: 1
  target: ["operator/command[0:3]"]
  target_vel: [operator/command_vel]
  horizon_steps: 50
  segment_stride: 5
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 3, num_basis: 10, tau: 1.0, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: given}
  aggregator: bayesian
  loss: pairwise_nll
  full_cov: true
  latent_dim: 128
  encoder_hidden: [256, 256, 256]
  mean_hidden: [256, 256, 256]
  chol_hidden: [256, 256, 256]
  dropout: 0.0
  noise_var: 1.0e-6  # (m^2): 1 mm, the targets are TCP positions
train:
  epochs: 80
  batch_size: 256
  lr: 1.0e-3
  warmup_epochs: 1
  decay_epochs: 80
  final_lr_fraction: 0.01
  seed: 1234
closed_loop:
  space: xyz
  replan_every: 10
  modes: [mean, sample]
  rollouts: 100
