# TCE from scratch on the IL -> RL task (issue 16): the same env, controller (env.pd: teleop), context, ProDMP,
# budget and seeds as box_push_il_tce_cpu.yaml, with the CPU preset's from-scratch choices where a fresh
# policy needs them: a goal relative to the start configuration (an MLP mean ~ 0 would otherwise drive every
# joint to 0 rad), init_std 1 and the linear entropy schedule (box_push_fixed_target_tce_cpu.yaml).
base: box_push_il_tce_cpu.yaml
name: box_push_il_scratch_tce_cpu
algo: tce
mp:
  relative_goal: true
policy:
  init_std: 1.0
projection:
  entropy: linear
