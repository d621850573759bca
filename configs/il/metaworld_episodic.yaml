# A Meta-World task as an *episodic policy* for RL fine-tuning (issue 30): from the task's context at the episode
# start (object 1 and goal positions, observation values 4-6 and 36-38, m) to a Gaussian over the ProDMP
# parameters of the whole 500-step episode (6.25 s) in the coordinates the episodic env's ProDMP commands
# (`MetaWorldEpisodicEnv.q`): the hand's mocap target x-y-z in cm and the finger command. The target is the
# demos' `desired/command` (metaworld builder v2), which the env's P-controller (env.pd: metaworld) turns back
# into the expert's actions exactly; one segment per demo at t_b = 0 (segment_stride >= the 500 steps, horizon
# 499 steps: the whole episode), starting at rest from the env's q at the reset (obs/q: the mocap target before
# the first step), the state the RL ProDMP is conditioned on. From the first command instead (c_{-1} := c_0, up to
# 1 cm away), parameters fitted to a hammer-v3 demo replay it 0/20 from the env's start, 20/20 fitted from it.
# ProDMP: 40 bases per coordinate, tau = the 6.25-s episode, alpha 25, alpha_x 2, width 2, the same as
# configs/rl/metaworld_il_{tce,top_erl}_cpu.yaml (--init checks every shared field). A ridge fit of each demo's
# command from the RL start state, executed in the episodic env (20 demos each,
# docs/notes/2026-12-25-metaworld-pilot.md): the reference's RL ProDMP (8 bases, tau 5, alpha 10, alpha_x 3,
# width 5, Table B.1) replays 20/20 reach-v3 demos but 0/20 hammer-v3 ones (xyz RMSE 1.9 cm); 25 bases 9/20
# (0.32 cm), 40 bases 20/20 (0.23 cm): the hand's fast motions need the bases, not the finger.
# Loss: MSE of the mean trajectory, as box_push_episodic.yaml (--init takes only the mean). The task is
# data.path's: `--set data.path=datasets/metaworld/data/<task>`.
name: metaworld_episodic
data:
  path: datasets/metaworld/data/reach-v3
  observation_keys: ["obs/state[4:7]", "obs/state[36:39]"]
  history_steps: 1
  target: [desired/command]
  target_start: [obs/q]
  horizon_steps: 499
  segment_stride: 500
model:
  type: mp
  encoder: vector
  mp: {kind: prodmp, num_dof: 4, num_basis: 40, tau: 6.25, alpha: 25.0, alpha_phase: 2.0, basis_width: 2.0,
       init: given}
  aggregator: bayesian
  loss: mse
  full_cov: false
  latent_dim: 128
  encoder_hidden: [128, 128]
  mean_hidden: [128, 128]
  dropout: 0.0
train:
  epochs: 600
  batch_size: 32
  lr: 1.0e-3
  select_by: rmse
  weight_decay: 0.0  # as box_push_episodic.yaml: a small MSE's gradients would lose against the decay
  seed: 1234
closed_loop:  # one plan for the whole episode (what the policy file records as its action space)
  space: joint
  replan_every: 499
  modes: [mean]
