# IL -> RL (issue 16): TOP-ERL fine-tuning of the episodic IL policy (--init RUN), next to
# box_push_il_tce_cpu.yaml: the same task, controller (env.pd: teleop), context, ProDMP and env-step budget
# (100 iterations x 8 episodes = 120,000 steps, as TCE's 25 x 32), and the same protection of the imitation
# (initial std 0.05, no entropy lower bound); TOP-ERL's own settings are the CPU preset's
# (box_push_fixed_target_top_erl_cpu.yaml), whose critic warm-up (policy updates from iteration 10) also
# leaves the IL policy as it is until the critic has seen 80 episodes.
name: box_push_il_top_erl_cpu
algo: top_erl
env:
  id: mpil/BoxPushingFixedTarget-v0
  pd: teleop
  context: [14, 15, 16, 17, 18, 19, 20, 0, 1, 2, 3, 4, 5, 6]
  episodes: 8
  eval_episodes: 32
  eval_every: 10
mp:
  num_dof: 7
  num_basis: 25
  tau: 3.0
  alpha: 25.0
  alpha_phase: 2.0
  basis_width: 2.0
  relative_goal: false
policy:
  init_std: 0.05
  min_std: 1.0e-5
critic:
  lr: 3.0e-4
  weight_decay: 1.0e-5
projection:
  mean_bound: 0.05
  cov_bound: 5.0e-4
  entropy: none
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
  target_policy_rate: 0.1
  reward_scale: 0.01
train:
  iterations: 100
  lr: 3.0e-4
  weight_decay: 1.0e-5
  final_lr_fraction: 1.0
  dtype: float32
  device: cpu
