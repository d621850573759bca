# Paper config: TOP-ERL on hopper jump, sparse reward (mpil/HopperJumpSparse-v0, 250 steps of 8 ms), metric: the
# episode's max height (episodic-rl.md Sec. 6.6-6.7, the reference's shared_*.yaml; Table C.5 has critic lr
# 5e-5, the code 1e-4). 1 episode (250 env steps) per iteration, 15,000 iterations; 20 critic / 10 policy
# gradient steps on batches of 256 trajectories; both from the first iteration (once the buffer holds 256
# episodes). For a GPU (device auto). No learning-rate decay; float32 without mixed precision.
name: hopper_jump_sparse_top_erl
algo: top_erl
env:
  id: mpil/HopperJumpSparse-v0
  pd: hopper_jump
  episodes: 1
  eval_episodes: 64
  eval_every: 100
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
  lr: 1.0e-4
  weight_decay: 5.0e-5
projection:
  kind: kl
  mean_bound: 0.1
  cov_bound: 0.02
  trust_region_coeff: 1.0
  entropy: none
top_erl:
  buffer_size: 1000
  batch_size: 256
  critic_steps: 20
  policy_steps: 10
  critic_start: 1
  policy_start: 250
  max_segments: 25
  n_layer: 2
  n_head: 8
  n_embd: 128
  target_rate: 0.005
  target_update: step
  target_policy_rate: 0.005
  policy_loss: sum
train:
  iterations: 15000
  lr: 1.0e-4
  weight_decay: 5.0e-5
  final_lr_fraction: 1.0
  device: auto
  dtype: float32
