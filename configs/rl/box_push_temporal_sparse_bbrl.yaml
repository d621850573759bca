# Paper config: BBRL (full covariance) on box pushing, random box start and target, temporal sparse reward, as the TCE
# reference code runs it (episodic-rl.md Sec. 4 and Sec. 11: bounds 0.05 / 0.001, trust-region coefficient 10,
# set_variance, 38 envs x 2 episodes). The context is the reference's mask: joint positions, box and target
# poses (21 values). ~2 s per iteration on 2 CPU cores (simulation-bound), 7,500 iterations.
name: box_push_temporal_sparse_bbrl
env:
  id: mpil/BoxPushingTemporalSparse-v0
  context: [0, 1, 2, 3, 4, 5, 6, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27]
  episodes: 76
  eval_episodes: 152
  eval_every: 25
mp:
  num_basis: 8
  tau: 2.0
  alpha: 10.0
  alpha_phase: 3.0
  basis_width: 3.0
  weights_scale: 0.3
  goal_scale: 0.3
  auto_scale_basis: true
  relative_goal: false
policy:
  hidden: [128, 128]
  activation: leaky_relu
  min_std: 1.0e-4
critic:
  hidden: [256, 256]
  activation: leaky_relu
  lr: 3.0e-4
  epochs: 10
projection:
  kind: kl
  mean_bound: 0.05
  cov_bound: 1.0e-3
  trust_region_coeff: 10.0
  entropy: none
  set_variance: true
train:
  iterations: 7500
  lr: 3.0e-4
  epochs: 20
  lr_decay_iterations: 10000
  device: auto
  dtype: float64
