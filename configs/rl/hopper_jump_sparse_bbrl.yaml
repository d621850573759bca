# Paper config: BBRL-Cov on hopper jump, sparse reward, from the dissertation's Table B.4 (the TCE reference
# code has no BBRL hopper config): 64 episodes per iteration, 32x2 tanh, lr 1e-4 for both networks, 100
# epochs, KL bounds 0.005 / 0.00005, trust-region coefficient 10; the reference's context mask (3 joint angles,
# goal x).
base: hopper_jump_sparse_tce.yaml
name: hopper_jump_sparse_bbrl
algo: bbrl
env:
  context: [3, 4, 5, 15]
policy:
  hidden: [32, 32]
  activation: tanh
critic:
  hidden: [32, 32]
  activation: tanh
  epochs: 100
projection:
  mean_bound: 0.005
  cov_bound: 5.0e-05
  trust_region_coeff: 10.0
  set_variance: true
train:
  epochs: 100
  reward_event: ''
