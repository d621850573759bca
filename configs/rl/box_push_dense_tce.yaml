# Paper config: TCE on box pushing, random box start and target, dense reward (episodic-rl.md Sec. 5.6 with
# the zipped reference values of Sec. 11). For a GPU (device auto): ~20-40 s per iteration on 2 CPU cores,
# 7,500 iterations. The policy sees the whole reset observation (the reference adds a constant time 0).
name: box_push_dense_tce
algo: tce
env:
  id: mpil/BoxPushingDense-v0
  episodes: 152
  eval_episodes: 152
  eval_every: 25
mp:
  num_dof: 7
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
  lr: 1.0e-3
  epochs: 50
projection:
  kind: kl
  mean_bound: 0.05
  cov_bound: 5.0e-4
  trust_region_coeff: 1.0
  entropy: linear
  entropy_target: 0.0
train:
  iterations: 7500
  lr: 3.0e-4
  epochs: 50
  decay_iterations: 10000
  num_points: 25
  gae_lambda: 0.95
  device: auto
  dtype: float64
