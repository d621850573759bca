# TCE from scratch on the box-pushing benchmark: box_push_random_il_tce_cpu.yaml's task, controller (env.pd:
# teleop, as every row of the comparison), context, ProDMP and 1 M-step budget, with the from-scratch choices of
# the CPU presets (box_push_il_scratch_tce_cpu.yaml): a goal relative to the start configuration, init_std 1,
# the linear entropy schedule.
base: box_push_random_il_tce_cpu.yaml
name: box_push_random_scratch_tce_cpu
algo: tce
mp:
  relative_goal: true
policy:
  init_std: 1.0
projection:
  entropy: linear
