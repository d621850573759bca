# The known-answer task for TOP-ERL (mpil.rl.rollout.BanditCollector; see bandit.yaml): c ~ U(-1, 1), reward
# -(y_t - c f_t)^2 on a 1-DoF ProDMP over 25 steps; the optimum parameters are c theta_f (return 0). A small
# critic (1 layer, width 32), 16 episodes per iteration, critic updates from the first iteration and policy
# updates from the fifth, and the target policy set to the policy after every iteration (rate 1, as TCE's
# behaviour policy): the run is ~1000x shorter than the reference's. Solved in 40 iterations
# (tests/test_rl_top_erl.py):
#   mpil finetune --config configs/rl/bandit_top_erl.yaml --out runs/rl/bandit_top_erl
name: bandit_top_erl
algo: top_erl
env:
  id: bandit
  episodes: 16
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
  lr: 1.0e-3
projection:
  mean_bound: 0.2
  cov_bound: 0.05
  entropy: none
top_erl:
  buffer_size: 512
  batch_size: 32
  critic_steps: 40
  policy_steps: 10
  critic_start: 1
  policy_start: 5
  n_layer: 1
  n_head: 2
  n_embd: 32
  target_policy_rate: 1.0
train:
  iterations: 40
  lr: 1.0e-3
  final_lr_fraction: 1.0
  dtype: float32
  device: cpu
