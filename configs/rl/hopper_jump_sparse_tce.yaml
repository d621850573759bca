# Paper config: TCE on hopper jump, sparse reward (mpil/HopperJumpSparse-v0, 250 steps of 8 ms), metric: the
# episode's max height (episodic-rl.md Sec. 5.6 and 11). For a GPU (device auto): ~8-12 s per iteration on
# 2 CPU cores, 3,000 iterations. The reference's make_mdp_reward: the rewards from the take-off on are moved onto
# the take-off step (train.reward_event), since the sparse env pays at the last step, which no TCE segment holds.
name: hopper_jump_sparse_tce
algo: tce
env:
  id: mpil/HopperJumpSparse-v0
  pd: hopper_jump
  episodes: 64
  eval_episodes: 64
  eval_every: 25
mp:
  num_dof: 3
  num_basis: 3
  tau: 0.8
  alpha: 10.0
  alpha_phase: 3.0
  basis_width: 3.0
  weights_scale: 1.0
  goal_scale: 1.0
  auto_scale_basis: true
  relative_goal: false
policy:
  hidden: [128, 128]
  activation: leaky_relu
  min_std: 1.0e-4
critic:
  hidden: [128, 128]
  activation: leaky_relu
  lr: 1.0e-4
  epochs: 50
projection:
  kind: kl
  mean_bound: 0.1
  cov_bound: 0.02
  trust_region_coeff: 1.0
  entropy: none
train:
  iterations: 3000
  lr: 1.0e-4
  epochs: 50
  decay_iterations: 10000
  num_points: 25
  gae_lambda: 0.95
  reward_event: take_off_step
  device: auto
  dtype: float64
