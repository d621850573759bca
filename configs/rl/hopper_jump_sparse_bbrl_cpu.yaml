# CPU preset: BBRL on hopper jump, sparse reward, on the TCE preset's budget, bounds and initial std (32
# episodes, 40 iterations, KL 0.1 / 0.02, std 3) for a side-by-side comparison; BBRL's own update: the episode as one datum, the
# reference's context mask (the 3 joint angles and the goal x), trust-region coefficient 10, set_variance,
# 20 policy / 10 critic epochs. (Table B.4's BBRL hopper bounds 0.005 / 0.00005 are for 64 episodes over
# thousands of iterations.)
base: hopper_jump_sparse_tce_cpu.yaml
name: hopper_jump_sparse_bbrl_cpu
algo: bbrl
env:
  context: [3, 4, 5, 15]
critic:
  epochs: 10
projection:
  trust_region_coeff: 10.0
  set_variance: true
train:
  epochs: 20
  reward_event: ''
