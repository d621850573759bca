# Paper config: BBRL-Cov on hopper jump, sparse reward, from the dissertation's Table B.4 (the TCE reference
# code has no BBRL hopper config): 64 episodes per iteration, 32x2 tanh, lr 1e-4 for both networks, 100
# epochs, KL bounds 0.005 / 0.00005, trust-region coefficient 10; the reference's context mask (3 joint angles,
# goal x).
name: hopper_jump_sparse_bbrl
env:
  id: mpil/HopperJumpSparse-v0
  pd: hopper_jump
  context: [3, 4, 5, 15]
  episodes: 64
  eval_episodes: 64
  eval_every: 25
mp:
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
  hidden: [32, 32]
  activation: tanh
  min_std: 1.0e-4
critic:
  hidden: [32, 32]
  activation: tanh
  lr: 1.0e-4
  epochs: 100
projection:
  kind: kl
  mean_bound: 0.005
  cov_bound: 5.0e-5
  trust_region_coeff: 10.0
  entropy: none
  set_variance: true
train:
  iterations: 3000
  lr: 1.0e-4
  epochs: 100
  lr_decay_iterations: 10000
  device: auto
  dtype: float64
