# Box pushing as an *episodic policy* for RL fine-tuning (issue 16): from the observations at the episode start
# (box pose, the arm's joints) to a Gaussian over the ProDMP parameters of the whole 3-s episode in joint
# space, starting from the arm's start state (init: given). One segment per demo at t_b = 0
# (segment_stride >= the 150 steps, horizon 149 steps: the whole episode). The target is the demo's desired
# joints, i.e. what the operator's stiff PD (TELEOP_PD) tracked: the RL configs box_push_il_*.yaml execute it
# through the same gains (env.pd: teleop). 25 bases per joint: with 8 a fitted demo loses yaw accuracy
# (29/30 replayed vs 30/30, `mpil bench replay`). The ProDMP settings must equal the RL config's mp section.
# Loss: MSE of the mean trajectory (the ProDMP+MSE variant): --init takes only the mean (the RL covariance
# starts at policy.init_std), and the pairwise NLL with a full 182x182 factor costs ~12x more per epoch here.
name: box_push_episodic
data:
  path: datasets/box_push/data
  observation_keys: [obs/box_pos, obs/box_quat, obs/joint_pos]
  history_steps: 1
  target: [desired/joint_pos]
  target_vel: [desired/joint_vel]
  horizon_steps: 149
  segment_stride: 150
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 7, num_basis: 25, tau: 3.0, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: given}
  aggregator: bayesian
  loss: mse
  full_cov: false
  latent_dim: 128
  encoder_hidden: [128, 128]
  mean_hidden: [128, 128]
  dropout: 0.0
train:
  epochs: 600
  batch_size: 32
  lr: 1.0e-3
  select_by: rmse
  # No weight decay: the MSE here is ~1e-3 rad^2, so its gradients are far below Adam's coupled L2 term and the
  # decay, not the data, drives the weights (with 5e-5 the nets shrank ~5x, train = valid loss at 0.0022, IL
  # only 0.40; without it 0.0001 / 0.0013 and 0.93; with 3 x 256 hidden layers every weight reached 0)
  weight_decay: 0.0
  seed: 1234
closed_loop:  # one plan for the whole episode in the arm's joints (what its policy file records as its action space)
  space: joint
  replan_every: 149
  modes: [mean]
