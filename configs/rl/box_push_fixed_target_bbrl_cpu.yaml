# CPU preset (2 cores, minutes): BBRL on box pushing with a random box start and the fixed target
# (mpil/BoxPushingFixedTarget-v0, dense reward, 150 steps = 3 s), side by side with
# box_push_fixed_target_tce_cpu.yaml: the same task, budget (32 episodes x 100 iterations), ProDMP, context,
# initial parameter std (0.5) and KL bounds (0.2 / 0.005, chosen for TCE in 40-iteration probes, docs/rl.md;
# the reference's BBRL box bounds are 0.05 / 0.001); BBRL's own update (Sec. 4): the episode as one datum,
# trust-region coefficient 10, set_variance, 20 policy / 10 critic epochs, lr 3e-4 for both, no entropy schedule.
# Differences from the paper config (box_push_dense_bbrl.yaml) otherwise as in the TCE preset: 32 episodes
# instead of 152, a 64x2 critic, the box pose as the context, a goal relative to the start configuration.
base: box_push_fixed_target_tce_cpu.yaml
name: box_push_fixed_target_bbrl_cpu
algo: bbrl
critic:
  lr: 0.0003
  epochs: 10
projection:
  trust_region_coeff: 10.0
  entropy: none
  set_variance: true
train:
  epochs: 20
