# CPU preset (2 cores, minutes): TOP-ERL on hopper jump, sparse reward, next to hopper_jump_sparse_tce_cpu.yaml
# (same task, ProDMP, policy, initial std 3 and trust-region bounds; the same 320,000 env steps: 160 iterations
# of 8 episodes instead of 40 of 32). Differences from the paper config (hopper_jump_sparse_top_erl.yaml) and why,
# all CPU time: a 1-layer, 4-head, width-64 critic; batches of 32 trajectories; 8 critic and 20 policy steps per
# iteration (with 4, as in the box preset, the mean moved 0.005 of its 0.1 KL bound per iteration); critic from
# iteration 1, policy from 10 (once 80 episodes are stored) instead of 250; the target policy follows at rate 0.1
# instead of 0.005 (with 0.005 and 160 iterations the trust region would hold the policy near its start); lr 3e-4
# for the critic, 1e-3 for the policy; rewards scaled by 0.1 for the critic (returns ~3-15); and, as in the TCE
# preset, the reference's make_mdp_reward (train.reward_event: the sparse reward moved to the take-off step).
# Without the shift the critic's targets before the last segment need V to know a max height reached earlier,
# which the state does not hold: a probe without it (4 policy steps) fell from train return 9.6 to 4.8 (docs/rl.md).
name: hopper_jump_sparse_top_erl_cpu
algo: top_erl
env:
  id: mpil/HopperJumpSparse-v0
  pd: hopper_jump
  episodes: 8
  eval_episodes: 16
  eval_every: 20
policy:
  init_std: 3.0
mp:
  num_dof: 3
  num_basis: 3
  tau: 0.8
  weights_scale: 1.0
  goal_scale: 1.0
critic:
  lr: 3.0e-4
  weight_decay: 1.0e-5
projection:
  mean_bound: 0.1
  cov_bound: 0.02
  entropy: none
top_erl:
  buffer_size: 2000
  batch_size: 32
  critic_steps: 8
  policy_steps: 20
  critic_start: 1
  policy_start: 10
  n_layer: 1
  n_head: 4
  n_embd: 64
  target_policy_rate: 0.1
  reward_scale: 0.1
train:
  iterations: 160
  reward_event: take_off_step
  lr: 1.0e-3
  weight_decay: 1.0e-5
  final_lr_fraction: 1.0
  dtype: float32
  device: cpu
