# CPU preset (2 cores, minutes): TOP-ERL on box pushing with a random box start and the fixed target
# (mpil/BoxPushingFixedTarget-v0, dense reward, 150 steps = 3 s), next to box_push_fixed_target_tce_cpu.yaml
# (same task, ProDMP, policy and context). Differences from the paper config (box_push_dense_top_erl.yaml) and
# why, all CPU time (episodic-rl.md Sec. 11's estimate): 8 episodes per iteration; a 1-layer, 4-head, width-64
# critic; batches of 32 trajectories, 8 critic and 4 policy steps per iteration; critic from iteration 1 and
# policy from 10 (once 80 episodes are stored) instead of 300 / 2,000; the target policy follows at rate 0.1
# instead of 0.005 (with 0.005 and a few hundred iterations the trust region would hold the policy at its
# start); critic lr 3e-4; rewards scaled by 0.01 for the critic (returns ~ -180 -> -1.8: a critic starting at
# 0 needs thousands of steps to reach the unscaled scale); 400 iterations (480k env steps, about the wall time
# of the TCE preset's 200 iterations on this machine). The policy sees only the box pose; a relative goal, tau = the 3 s episode (as the
# TCE preset).
name: box_push_fixed_target_top_erl_cpu
algo: top_erl
env:
  id: mpil/BoxPushingFixedTarget-v0
  context: [14, 15, 16, 17, 18, 19, 20]
  episodes: 8
  eval_episodes: 32
  eval_every: 20
mp:
  num_dof: 7
  num_basis: 8
  tau: 3.0
  relative_goal: true
policy:
  hidden: [128, 128]
  min_std: 1.0e-5
critic:
  lr: 3.0e-4
  weight_decay: 1.0e-5
projection:
  mean_bound: 0.05
  cov_bound: 5.0e-4
  entropy: linear
top_erl:
  buffer_size: 2000
  batch_size: 32
  critic_steps: 8
  policy_steps: 4
  critic_start: 1
  policy_start: 10
  n_layer: 1
  n_head: 4
  n_embd: 64
  target_policy_rate: 0.1
  reward_scale: 0.01
train:
  iterations: 400
  lr: 3.0e-4
  weight_decay: 1.0e-5
  final_lr_fraction: 1.0
  dtype: float32
  device: cpu
