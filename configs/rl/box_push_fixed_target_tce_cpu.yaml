# CPU preset (2 cores, minutes): TCE on box pushing with a random box start and the fixed target
# (mpil/BoxPushingFixedTarget-v0, dense reward, 150 steps = 3 s). Differences from the paper config
# (box_push_dense_tce.yaml) and why: 32 episodes per iteration instead of 152 (CPU time); a 64x2 critic with
# 20 epochs instead of 256x2 with 50 (episodic-rl.md Sec. 11's CPU estimate); the policy sees only the box pose
# (the target is fixed, the arm's start follows from the box by IK); a goal relative to the start
# configuration, so the initial policy (mean ~ 0) stays at the box instead of driving every joint to 0 rad;
# tau = the 3 s episode; an initial parameter std of 0.5 instead of 1 and KL bounds 0.2 / 0.005 instead of
# the reference's (measured in 40-iteration probes, docs/rl.md: the mean moves by the full bound every
# iteration, and with std 1 the covariance cannot shrink within a CPU run); 100 iterations (CPU time).
name: box_push_fixed_target_tce_cpu
algo: tce
env:
  id: mpil/BoxPushingFixedTarget-v0
  context: [14, 15, 16, 17, 18, 19, 20]
  episodes: 32
  eval_episodes: 32
  eval_every: 10
mp:
  num_dof: 7
  num_basis: 8
  tau: 3.0
  relative_goal: true
policy:
  hidden: [128, 128]
  init_std: 0.5
critic:
  hidden: [64, 64]
  epochs: 20
projection:
  mean_bound: 0.2
  cov_bound: 0.005
train:
  iterations: 100
  epochs: 50
  lr: 3.0e-4
  device: cpu
