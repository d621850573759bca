# The known-answer task (mpil.rl.rollout.BanditCollector): a one-step episodic task, no simulator. Context
# c ~ U(-1, 1); reward -(y_t - c f_t)^2 on a 1-DoF ProDMP; the optimum parameters are c theta_f (return 0).
# TCE (this file) and BBRL (bandit_bbrl.yaml) solve it in 30 iterations (tests/test_rl_algorithms.py); a smoke
# test of the whole loop:
#   mpil finetune --config configs/rl/bandit.yaml --out runs/rl/bandit
name: bandit
algo: tce
env:
  id: bandit
  episodes: 64
  eval_episodes: 64
  eval_every: 5
mp:
  num_dof: 1
  num_basis: 4
  tau: 1.0
  weights_scale: 1.0
  goal_scale: 1.0
  auto_scale_basis: false
policy:
  hidden: [32, 32]
  init_std: 0.3
critic:
  hidden: [32, 32]
  epochs: 20
projection:
  mean_bound: 0.2
  cov_bound: 0.05
  entropy: none
train:
  iterations: 30
  epochs: 20
  lr: 1.0e-3
  num_points: 6
  device: cpu
