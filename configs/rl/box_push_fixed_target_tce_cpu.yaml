# CPU preset (2 cores, minutes): TCE on box pushing with a random box start and the fixed target
# (mpil/BoxPushingFixedTarget-v0, dense reward, 150 steps = 3 s). Differences from the paper config
# (box_push_dense_tce.yaml) and why: 32 episodes per iteration instead of 152 (CPU time); a 64x2 critic with
# 20 epochs instead of 256x2 with 50 (episodic-rl.md Sec. 11's CPU estimate); the policy sees only the box pose
# (the target is fixed, the arm's start follows from the box by IK); a goal relative to the start
# configuration, so the initial policy (mean ~ 0) stays at the box instead of driving every joint to 0 rad;
# tau = the 3 s episode.
name: box_push_fixed_target_tce_cpu
env:
  id: mpil/BoxPushingFixedTarget-v0
  context: [14, 15, 16, 17, 18, 19, 20]
  episodes: 32
  eval_episodes: 32
  eval_every: 10
mp:
  num_basis: 8
  tau: 3.0
  relative_goal: true
policy:
  hidden: [128, 128]
critic:
  hidden: [64, 64]
  epochs: 20
train:
  iterations: 200
  epochs: 50
  lr: 3.0e-4
  device: cpu
