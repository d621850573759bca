# Paper config: TOP-ERL on a Meta-World task in the episodic form (mpil/MetaWorld-<task>-v0, 500 steps, success
# at the last step). Values: the dissertation's Table C.2 (TOP-ERL column: 2 episodes per iteration, gamma 1,
# KL bounds 0.005 / 0.0005, trust-region coefficient 1, 15 policy epochs at lr 1e-3, 50 critic steps at lr 5e-5
# (AdamW), batch 256 trajectories, buffer 3,000, Polyak rate 5e-3, 128x2 leaky_relu policy, initial std 1, a
# 2-layer transformer critic with 8 heads of 16 dimensions, sequences up to 1,024); what the table does not give,
# from the reference code's Meta-World config (episodic-rl.md Sec. 6.5-6.7): weight decay 1e-5 for both, min_std
# 1e-5, no entropy schedule (null), critic updates from iteration 1 and policy updates from 200, the ProDMP the
# TCE config's (8 bases, tau 5, alpha 10, alpha_x 3, bandwidth 5, scales 0.1, auto-scaled, relative goal, Table
# C.4's "movement primitive hyper-parameters taken from TCE"), float32. 10,000 iterations = 10 M env steps, the
# budget of the dissertation's Meta-World result (Sec. 5.5: 98 % IQM after 10 M; the code runs 25,000).
# Not reproduced: the reference's downsampling of the stored episodes by 5 before the updates (mpil's TOP-ERL
# learns from every step) and its mixed precision. For a GPU (device auto).
name: metaworld_top_erl
algo: top_erl
env:
  id: mpil/MetaWorld-reach-v3-v0
  pd: metaworld
  episodes: 2
  eval_episodes: 16
  eval_every: 50
mp:
  num_dof: 4
  num_basis: 8
  tau: 5.0
  alpha: 10.0
  alpha_phase: 3.0
  basis_width: 5.0
  weights_scale: 0.1
  goal_scale: 0.1
  auto_scale_basis: true
  relative_goal: true
policy:
  hidden: [128, 128]
  activation: leaky_relu
  min_std: 1.0e-5
  init_std: 1.0
critic:
  lr: 5.0e-5
  weight_decay: 1.0e-5
projection:
  kind: kl
  mean_bound: 0.005
  cov_bound: 5.0e-4
  trust_region_coeff: 1.0
  entropy: none
top_erl:
  buffer_size: 3000
  batch_size: 256
  critic_steps: 50
  policy_steps: 15
  critic_start: 1
  policy_start: 200
  max_segments: 25
  n_layer: 2
  n_head: 8
  n_embd: 128
  dropout: 0.0
  layer_norm: true
  target_rate: 0.005
  target_update: step
  target_policy_rate: 0.005
  policy_loss: sum
  gamma: 1.0
train:
  iterations: 10000
  lr: 1.0e-3
  weight_decay: 1.0e-5
  final_lr_fraction: 1.0
  device: auto
  dtype: float32
