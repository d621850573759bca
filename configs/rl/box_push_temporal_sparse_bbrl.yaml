# Paper config: BBRL (full covariance) on box pushing, random box start and target, temporal sparse reward, as the TCE
# reference code runs it (episodic-rl.md Sec. 4 and Sec. 11: bounds 0.05 / 0.001, trust-region coefficient 10,
# set_variance, 38 envs x 2 episodes). The context is the reference's mask: joint positions, box and target
# poses (21 values). ~2 s per iteration on 2 CPU cores (simulation-bound), 7,500 iterations.
base: box_push_dense_bbrl.yaml
name: box_push_temporal_sparse_bbrl
algo: bbrl
env:
  id: mpil/BoxPushingTemporalSparse-v0
  episodes: 76
