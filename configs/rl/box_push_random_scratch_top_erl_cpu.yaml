# TOP-ERL from scratch on the box-pushing benchmark: box_push_random_il_top_erl_cpu.yaml's task, controller,
# context, ProDMP and budget, with the from-scratch choices of box_push_il_scratch_top_erl_cpu.yaml (a relative
# goal, init_std 1, the linear entropy schedule).
base: box_push_random_il_top_erl_cpu.yaml
name: box_push_random_scratch_top_erl_cpu
algo: top_erl
mp:
  relative_goal: true
policy:
  init_std: 1.0
projection:
  entropy: linear
