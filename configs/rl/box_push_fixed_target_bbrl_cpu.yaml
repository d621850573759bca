# CPU preset (2 cores, minutes): BBRL on box pushing with a random box start and the fixed target
# (mpil/BoxPushingFixedTarget-v0, dense reward, 150 steps = 3 s). Differences from the paper config
# (box_push_dense_bbrl.yaml) and why: 32 episodes per iteration instead of 152 (CPU time); a 64x2 critic with
# 20 epochs instead of 256x2 with 50 (episodic-rl.md Sec. 11's CPU estimate); the policy sees only the box pose
# (the target is fixed, the arm's start follows from the box by IK); a goal relative to the start
# configuration, so the initial policy (mean ~ 0) stays at the box instead of driving every joint to 0 rad;
# tau = the 3 s episode. BBRL's own settings (Sec. 4): KL bounds 0.05 / 0.001, trust-region coefficient 10,
# set_variance, 20 policy / 10 critic epochs, lr 3e-4 for both, no entropy schedule.
name: box_push_fixed_target_bbrl_cpu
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
  epochs: 10
  lr: 3.0e-4
projection:
  cov_bound: 0.001
  trust_region_coeff: 10.0
  entropy: none
  set_variance: true
train:
  iterations: 200
  epochs: 20
  lr: 3.0e-4
  device: cpu
