# TCE from scratch on the IL -> RL task (issue 16): the same env, controller (env.pd: teleop), context, ProDMP,
# budget and seeds as box_push_il_tce_cpu.yaml, with the CPU preset's from-scratch choices where a fresh
# policy needs them: a goal relative to the start configuration (an MLP mean ~ 0 would otherwise drive every
# joint to 0 rad), init_std 1 and the linear entropy schedule (box_push_fixed_target_tce_cpu.yaml).
name: box_push_il_scratch_tce_cpu
env:
  id: mpil/BoxPushingFixedTarget-v0
  pd: teleop
  context: [14, 15, 16, 17, 18, 19, 20, 0, 1, 2, 3, 4, 5, 6]
  episodes: 32
  eval_episodes: 32
  eval_every: 5
mp:
  num_basis: 25
  tau: 3.0
  alpha: 25.0
  alpha_phase: 2.0
  basis_width: 2.0
  relative_goal: true
policy:
  hidden: [128, 128]
critic:
  hidden: [64, 64]
  epochs: 20
train:
  iterations: 25
  epochs: 50
  lr: 3.0e-4
  device: cpu
