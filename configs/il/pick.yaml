# Picking with a shift in the dissertation's 7-DoF joint space (Table 3.3; docs/results/pick.md): a ProDMP over
# the IK's 7 joint targets planning the next 1 s (not "to the end" as configs/il/pick_4s.yaml), replanned every
# 0.2 s, on 500 demos (`mpil build-dataset pick --out datasets/pick500/data --num-demos 500`). The observation
# adds the TCP position and the two finger joints (whether the cube is held) and leaves out the joint velocities
# (with them a slow arm reads as "closing" and stays slow). Plans "to the end" average the late phases of the
# demos (the lift) and never reach the cube: 0 % with these observations too.
# 3 x 512 hidden layers for the encoder and the mean decoder and 80 epochs: run H of
# docs/notes/2026-12-15-pick-joint-space.md had 3 x 128 and 40 epochs (44 % / 63 %), 3 x 256 gave 72 % mean over
# 3 seeds; the plans must put the TCP within 1 cm of the cube centre through seven learned joint angles.
name: pick
data:
  path: datasets/pick500/data
  observation_keys: [obs/joint_pos, obs/ee_pos, obs/object_pos, "obs/state[14:16]"]
  history_steps: 1
  target: [desired/joint_pos]
  target_vel: [desired/joint_vel]
  horizon_steps: 50
  segment_stride: 5
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 7, num_basis: 10, tau: 1.0, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: given}
  aggregator: bayesian
  loss: pairwise_nll
  full_cov: true
  latent_dim: 128
  encoder_hidden: [512, 512, 512]
  mean_hidden: [512, 512, 512]
  chol_hidden: [256, 256, 256]
  dropout: 0.0
  noise_var: 1.0e-6  # (rad^2)
train:
  epochs: 80
  batch_size: 256
  lr: 1.0e-3
  warmup_epochs: 1
  decay_epochs: 80
  final_lr_fraction: 0.01
  seed: 1234
closed_loop:
  space: joint
  replan_every: 10
  modes: [mean, sample]
  rollouts: 100
