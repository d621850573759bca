# Paper config: BBRL (full covariance) on box pushing, random box start and target, dense reward, as the TCE
# reference code runs it (episodic-rl.md Sec. 4 and Sec. 11: bounds 0.05 / 0.001, trust-region coefficient 10,
# set_variance, 38 envs x 4 episodes). The context is the reference's mask: joint positions, box and target
# poses (21 values). ~2 s per iteration on 2 CPU cores (simulation-bound), 7,500 iterations.
base: box_push_dense_tce.yaml
name: box_push_dense_bbrl
algo: bbrl
env:
  context: [0, 1, 2, 3, 4, 5, 6, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27]
critic:
  lr: 0.0003
  epochs: 10
projection:
  cov_bound: 0.001
  trust_region_coeff: 10.0
  entropy: none
  set_variance: true
train:
  epochs: 20
