# Paper config: TOP-ERL on box pushing, random box start and target, dense reward (episodic-rl.md
# Sec. 6.6-6.7: the reference's shared_*.yaml, which produced the published curves; Sec. 11 lists where the
# dissertation's Tables C.3-C.5 differ: mean bound 0.005 and buffer 7,000 in the table, 0.05 and 5,000 in the code). 4 episodes (400 env steps) per iteration,
# 35,000 iterations (14 M env steps); 30 critic / 15 policy gradient steps per iteration on batches of 512
# trajectories; critic from iteration 300, policy from 2,000. For a GPU (device auto); on 2 CPU cores one
# update takes minutes (mpil bench rl). No learning-rate decay (final_lr_fraction 1); the reference's mixed
# precision is not used (float32 throughout).
name: box_push_dense_top_erl
algo: top_erl
env:
  id: mpil/BoxPushingDense-v0
  episodes: 4
  eval_episodes: 152
  eval_every: 100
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
  hidden: [256, 256]
  activation: leaky_relu
  min_std: 1.0e-5
critic:
  lr: 5.0e-5
  weight_decay: 1.0e-5
projection:
  kind: kl
  mean_bound: 0.05
  cov_bound: 5.0e-4
  trust_region_coeff: 1.0
  entropy: linear
  entropy_target: 0.0
top_erl:
  buffer_size: 5000
  batch_size: 512
  critic_steps: 30
  policy_steps: 15
  critic_start: 300
  policy_start: 2000
  max_segments: 25
  n_layer: 2
  n_head: 8
  n_embd: 128
  dropout: 0.0
  layer_norm: true
  target_rate: 0.005
  target_update: step
  target_policy_rate: 0.005
  policy_loss: sum
  gamma: 1.0
train:
  iterations: 35000
  lr: 3.0e-4
  weight_decay: 1.0e-5
  final_lr_fraction: 1.0
  device: auto
  dtype: float32
