# CPU preset (2 cores, minutes): TCE from scratch on a Meta-World task (reach-v3 by default; `--set
# env.id=mpil/MetaWorld-<task>-v0`). Differences from the paper config (metaworld_tce.yaml) and why: the policy
# sees the task's context only (object 1 and goal positions, observation values 4-6 and 36-38, the IL policy's
# context, configs/il/metaworld_episodic.yaml); parameters in the env's own units (weight and goal scales 1, no
# auto-scaled basis: 1 = 1 cm of the mocap target) with an initial std of 3 cm and KL bounds 0.2 / 0.005 instead
# of 0.005 / 0.0005, so that the mean can travel the 10-30 cm from the hand to a goal within a CPU run (with the
# reference's bounds it moves ~0.1 std per iteration and needs its thousands of iterations); a 64x2 critic with
# 20 epochs (CPU time, as box_push_fixed_target_tce_cpu.yaml); an evaluation every 5 iterations; 30 iterations
# (240,000 env steps) with the lr decay over them.
base: metaworld_tce.yaml
name: metaworld_tce_cpu
algo: tce
env:
  context: [4, 5, 6, 36, 37, 38]
  eval_every: 5
mp:
  weights_scale: 1.0
  goal_scale: 1.0
  auto_scale_basis: false
policy:
  init_std: 3.0
critic:
  hidden: [64, 64]
  epochs: 20
projection:
  mean_bound: 0.2
  cov_bound: 0.005
train:
  iterations: 30
  decay_iterations: 30
  device: cpu
