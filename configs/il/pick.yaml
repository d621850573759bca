# Picking with a shift (Sec. 3.5.4, Table 3.3): "an object-picking task in a 7-DoF joint space". At a replanning
# time t_b (every 1 s in closed loop) the model sees the current joint state and the latest cube position (one
# observation) and predicts a ProDMP distribution over the arm's 7 joint targets (the IK's desired joints of the
# demos, with their velocities) from the current command state to the end of the 4 s episode (horizon 4 s on
# the local grid, held after the end; tau 4 s). The gripper is no DoF of the ProDMP: the closed loop closes it
# by the env's rule (`PickShiftEnv.scripted_grip`: while the cube is between the fingers or held). Training
# segments every 5 steps (0.1 s) of the demos.
name: pick_prodmp
data:
  path: datasets/pick/data
  observation_keys: [obs/joint_pos, obs/joint_vel, obs/object_pos]
  history_steps: 1
  target: [desired/joint_pos]
  target_vel: [desired/joint_vel]
  horizon_steps: 200
  segment_stride: 5
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 7, num_basis: 10, tau: 4.0, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: given}
  aggregator: bayesian
  loss: pairwise_nll
  full_cov: true
  latent_dim: 128
  encoder_hidden: [128, 128, 128]
  mean_hidden: [128, 128, 128]
  chol_hidden: [256, 256, 256]
  dropout: 0.0
  noise_var: 1.0e-6  # (rad^2): 1 mrad, the targets are joint angles
train:
  epochs: 40
  batch_size: 256
  lr: 1.0e-3
  seed: 1234
closed_loop:
  space: joint
  replan_every: 50
  modes: [mean, sample]
  rollouts: 100
