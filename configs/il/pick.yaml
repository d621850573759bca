# Picking with a shift (Sec. 3.5.4, Table 3.3): 7-DoF joint space plus the gripper. At a replanning time t_b
# (every 1 s in closed loop) the model sees the current joint state and the latest cube position (one
# observation) and predicts a ProDMP distribution over the arm's joint targets (the IK's desired joints of
# the demos) and the gripper command from the current command state to the end of the 4 s episode
# (horizon 4 s on the local grid, held after the end; tau 4 s). Training segments every 5 steps (0.1 s) of the
# demos. 10 bases per DoF (88 parameters): with 25 (208 parameters, a 21,736-entry Cholesky factor) an epoch
# took 40 s on the shared 2-core machine, too slow for the 100 epochs it needs there.
name: pick_prodmp
data:
  path: datasets/pick/data
  observation_keys: [obs/joint_pos, obs/joint_vel, obs/object_pos]
  history_steps: 1
  target: [desired/joint_pos, "operator/command[3:4]"]
  horizon_steps: 200
  segment_stride: 5
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 8, num_basis: 10, tau: 4.0, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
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
  space: joint_gripper
  replan_every: 50
  modes: [mean, sample]
  rollouts: 100
