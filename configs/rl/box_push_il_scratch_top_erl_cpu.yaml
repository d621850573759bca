# TOP-ERL from scratch on the IL -> RL task (issue 16): box_push_il_top_erl_cpu.yaml's task, controller,
# context, ProDMP, budget and seeds, with the from-scratch choices of the CPU preset
# (box_push_fixed_target_top_erl_cpu.yaml): a relative goal, init_std 1, the linear entropy schedule.
base: box_push_il_top_erl_cpu.yaml
name: box_push_il_scratch_top_erl_cpu
algo: top_erl
mp:
  relative_goal: true
policy:
  init_std: 1.0
projection:
  entropy: linear
