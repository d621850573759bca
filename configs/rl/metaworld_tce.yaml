# Paper config: TCE on a Meta-World task in the episodic form (mpil/MetaWorld-<task>-v0: random context every
# episode, 500 steps, success at the last step; `--set env.id=mpil/MetaWorld-<task>-v0` for another of the 50).
# Values: the dissertation's Table B.1 (TCE column: 16 episodes per iteration, GAE lambda 0.95, gamma 1, KL
# bounds 0.005 / 0.0005, trust-region coefficient 1, 50 / 50 epochs, lr 3e-4 / 3e-4, 128x2 relu policy and
# critic, orthogonal initialisation, initial std 1, ProDMP with 8 bases and weight / goal scales 0.1); what the
# table does not give, from the reference code's Meta-World config (episodic-rl.md Sec. 5.6): tau 5, alpha 10,
# alpha_x 3, bandwidth 5, relative goal, auto-scaled basis, float32, 7,600 iterations with the linear lr decay to
# 1 % over all of them, the linear entropy schedule to 0, 25 time points (24 segments), evaluation every
# iteration. The policy sees the whole reset observation (the reference adds a constant time 0). The P-controller
# (env.pd: metaworld) is the reference's (environments.md Sec. 1.8). For a GPU (device auto): 7,600 x 8,000 =
# 61 M env steps; ~5-10 s per iteration of collection on 2 CPU cores.
name: metaworld_tce
algo: tce
env:
  id: mpil/MetaWorld-reach-v3-v0
  pd: metaworld
  episodes: 16
  eval_episodes: 16
  eval_every: 1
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
  activation: relu
  init_std: 1.0
critic:
  hidden: [128, 128]
  activation: relu
  lr: 3.0e-4
  epochs: 50
projection:
  kind: kl
  mean_bound: 0.005
  cov_bound: 5.0e-4
  trust_region_coeff: 1.0
  entropy: linear
  entropy_target: 0.0
train:
  iterations: 7600
  lr: 3.0e-4
  epochs: 50
  decay_iterations: 7600
  num_points: 25
  gae_lambda: 0.95
  device: auto
  dtype: float32
