# Paper config: TOP-ERL on box pushing, random box start and target, temporal sparse reward (episodic-rl.md
# Sec. 6.6-6.7: the reference's shared_*.yaml, which produced the published curves; Sec. 11 lists where the
# dissertation's Tables C.3-C.5 differ: policy start 400 in the table, 2,000 in the code). 4 episodes (400 env steps) per iteration,
# 35,000 iterations (14 M env steps); 30 critic / 15 policy gradient steps per iteration on batches of 512
# trajectories; critic from iteration 300, policy from 2,000. For a GPU (device auto); on 2 CPU cores one
# update takes minutes (mpil bench rl). No learning-rate decay (final_lr_fraction 1); the reference's mixed
# precision is not used (float32 throughout).
base: box_push_dense_top_erl.yaml
name: box_push_temporal_sparse_top_erl
algo: top_erl
env:
  id: mpil/BoxPushingTemporalSparse-v0
projection:
  mean_bound: 0.005
top_erl:
  buffer_size: 7000
