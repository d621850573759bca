# CPU preset (2 cores, minutes): TCE on hopper jump, sparse reward. Differences from hopper_jump_sparse_tce.yaml
# and why: 32 episodes per iteration instead of 64 (CPU time); a 64x2 critic with 20 epochs
# (episodic-rl.md Sec. 11's CPU estimate); lr 3e-4 for both networks instead of 1e-4, since the run is 50x
# shorter than the reference's (the KL bounds 0.1 / 0.02 still limit every step); an initial parameter std of
# 3 instead of 1: with std 1 none of 32 sampled episodes rises above the 1.5 m drop height, so the sparse
# reward's max-height term (10 x max_height) is flat for the whole batch (docs/rl.md); the reference's
# make_mdp_reward (train.reward_event: the sparse reward moved to the take-off step, where the state predicts
# it; as in the paper config); 40 iterations (CPU time).
name: hopper_jump_sparse_tce_cpu
algo: tce
env:
  id: mpil/HopperJumpSparse-v0
  pd: hopper_jump
  episodes: 32
  eval_episodes: 16
  eval_every: 10
policy:
  init_std: 3.0
mp:
  num_dof: 3
  num_basis: 3
  tau: 0.8
  weights_scale: 1.0
  goal_scale: 1.0
critic:
  hidden: [64, 64]
  lr: 3.0e-4
  epochs: 20
projection:
  mean_bound: 0.1
  cov_bound: 0.02
  entropy: none
train:
  iterations: 40
  reward_event: take_off_step
  lr: 3.0e-4
  epochs: 50
  device: cpu
