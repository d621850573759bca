# CPU preset (2 cores, minutes): TOP-ERL from scratch on a Meta-World task (reach-v3 by default), next to
# metaworld_tce_cpu.yaml (the same context, ProDMP units, initial std and KL bounds, for the same reasons).
# Differences from the paper config (metaworld_top_erl.yaml) and why, all CPU time (as
# box_push_fixed_target_top_erl_cpu.yaml): 8 episodes per iteration; a 1-layer, 4-head, width-64 critic; batches
# of 32 trajectories, 8 critic and 4 policy steps per iteration; policy updates from iteration 5 (once 40 episodes
# are stored) instead of 200; the target policy follows at rate 0.1 instead of 0.005; critic lr 3e-4; rewards
# scaled by 0.01 for the critic (Meta-World's returns of O(1,000) -> O(10)); 60 iterations (240,000 env steps,
# the TCE preset's budget). Not run in the pilot (docs/notes/2026-12-25-metaworld-pilot.md).
base: metaworld_top_erl.yaml
name: metaworld_top_erl_cpu
algo: top_erl
env:
  context: [4, 5, 6, 36, 37, 38]
  episodes: 8
  eval_every: 10
mp:
  weights_scale: 1.0
  goal_scale: 1.0
  auto_scale_basis: false
policy:
  init_std: 3.0
critic:
  lr: 3.0e-4
projection:
  mean_bound: 0.2
  cov_bound: 0.005
top_erl:
  buffer_size: 2000
  batch_size: 32
  critic_steps: 8
  policy_steps: 4
  policy_start: 5
  n_layer: 1
  n_head: 4
  n_embd: 64
  target_policy_rate: 0.1
  reward_scale: 0.01
train:
  iterations: 60
  lr: 3.0e-4
  device: cpu
