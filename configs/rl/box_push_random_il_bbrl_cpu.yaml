# BBRL (the baseline: the episode as one datum) fine-tuning of the random-target episodic IL policy, next to
# box_push_random_il_tce_cpu.yaml: the same task, controller, context, ProDMP, budget and protection of the
# imitation; BBRL's own update as box_push_fixed_target_bbrl_cpu.yaml (trust-region coefficient 10,
# set_variance, 20 policy / 10 critic epochs, lr 3e-4 for both).
base: box_push_random_il_tce_cpu.yaml
name: box_push_random_il_bbrl_cpu
algo: bbrl
critic:
  lr: 0.0003
  epochs: 10
projection:
  trust_region_coeff: 10.0
  set_variance: true
train:
  epochs: 20
