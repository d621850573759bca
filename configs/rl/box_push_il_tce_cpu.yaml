# IL -> RL (issue 16): TCE fine-tuning of the episodic IL policy (configs/il/box_push_episodic.yaml, started
# with --init RUN) on the demos' own task: mpil/BoxPushingFixedTarget-v0 (random box start, fixed target, 3 s,
# dense reward). Controller: the operator's stiff joint PD the demos were recorded with (env.pd: teleop), so the
# imitation target (the demos' desired joints) is what the rollouts track; under the reference's soft gains the
# same trajectories replay 0/30 (`mpil bench replay`, docs/rl.md). The ProDMP is the IL model's (25 bases per
# joint, tau = the 3-s episode, alpha 25, alpha_x 2, width 2, absolute goal): --init checks every field.
# Context: box position and quaternion, then the arm's joints (the IL observation keys obs/box_pos, obs/box_quat,
# obs/joint_pos in that order). Budget and critic: the CPU preset's (32 episodes per iteration, 64x2 critic,
# 20 epochs). What protects the imitation (docs/rl.md): a small initial std (0.05 parameter units, about 1 cm
# of rod-tip noise) and no entropy lower bound (the linear schedule towards 0 nats per dimension would *raise*
# the entropy of a policy that starts below it); the KL trust region is relative to that covariance.
# From scratch: box_push_il_scratch_tce_cpu.yaml, the same task, budget and seeds.
name: box_push_il_tce_cpu
algo: tce
env:
  id: mpil/BoxPushingFixedTarget-v0
  pd: teleop
  context: [14, 15, 16, 17, 18, 19, 20, 0, 1, 2, 3, 4, 5, 6]
  episodes: 32
  eval_episodes: 32
  eval_every: 5
mp:
  num_dof: 7
  num_basis: 25
  tau: 3.0
  alpha: 25.0
  alpha_phase: 2.0
  basis_width: 2.0
  relative_goal: false
policy:
  init_std: 0.05
critic:
  hidden: [64, 64]
  epochs: 20
projection:
  entropy: none
train:
  iterations: 25
  epochs: 50
  lr: 3.0e-4
  device: cpu
