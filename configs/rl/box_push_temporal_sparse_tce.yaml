# Paper config: TCE on box pushing, random box start and target, temporal sparse reward (episodic-rl.md Sec. 5.6 with
# the zipped reference values of Sec. 11). For a GPU (device auto): ~20-40 s per iteration on 2 CPU cores,
# 7,500 iterations. The policy sees the whole reset observation (the reference adds a constant time 0).
base: box_push_dense_tce.yaml
name: box_push_temporal_sparse_tce
algo: tce
env:
  id: mpil/BoxPushingTemporalSparse-v0
  episodes: 76
train:
  lr: 0.0001
