# CPU preset: BBRL on hopper jump, sparse reward, on the TCE preset's budget, bounds and initial std (32
# episodes, 40 iterations, KL 0.1 / 0.02, std 3) for a side-by-side comparison; BBRL's own update: the episode as one datum, the
# reference's context mask (the 3 joint angles and the goal x), trust-region coefficient 10, set_variance,
# 20 policy / 10 critic epochs. (Table B.4's BBRL hopper bounds 0.005 / 0.00005 are for 64 episodes over
# thousands of iterations.)
name: hopper_jump_sparse_bbrl_cpu
env:
  id: mpil/HopperJumpSparse-v0
  pd: hopper_jump
  context: [3, 4, 5, 15]
  episodes: 32
  eval_episodes: 16
  eval_every: 10
policy:
  init_std: 3.0
mp:
  num_basis: 3
  tau: 0.8
  weights_scale: 1.0
  goal_scale: 1.0
critic:
  hidden: [64, 64]
  lr: 3.0e-4
  epochs: 10
projection:
  mean_bound: 0.1
  cov_bound: 0.02
  trust_region_coeff: 10.0
  entropy: none
  set_variance: true
train:
  iterations: 40
  lr: 3.0e-4
  epochs: 20
  device: cpu
