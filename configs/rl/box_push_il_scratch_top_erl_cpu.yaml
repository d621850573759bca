# TOP-ERL from scratch on the IL -> RL task (issue 16): box_push_il_top_erl_cpu.yaml's task, controller,
# context, ProDMP, budget and seeds, with the from-scratch choices of the CPU preset
# (box_push_fixed_target_top_erl_cpu.yaml): a relative goal, init_std 1, the linear entropy schedule.
name: box_push_il_scratch_top_erl_cpu
env:
  id: mpil/BoxPushingFixedTarget-v0
  pd: teleop
  context: [14, 15, 16, 17, 18, 19, 20, 0, 1, 2, 3, 4, 5, 6]
  episodes: 8
  eval_episodes: 32
  eval_every: 10
mp:
  num_basis: 25
  tau: 3.0
  alpha: 25.0
  alpha_phase: 2.0
  basis_width: 2.0
  relative_goal: true
policy:
  hidden: [128, 128]
  min_std: 1.0e-5
critic:
  lr: 3.0e-4
  weight_decay: 1.0e-5
projection:
  mean_bound: 0.05
  cov_bound: 5.0e-4
  entropy: linear
top_erl:
  buffer_size: 2000
  batch_size: 32
  critic_steps: 8
  policy_steps: 4
  critic_start: 1
  policy_start: 10
  n_layer: 1
  n_head: 4
  n_embd: 64
  old_policy_rate: 0.1
  reward_scale: 0.01
train:
  iterations: 100
  lr: 3.0e-4
  weight_decay: 1.0e-5
  lr_final_factor: 1.0
  dtype: float32
  device: cpu
