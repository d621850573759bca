# IL -> RL (issue 30): TCE fine-tuning of the episodic IL policy (configs/il/metaworld_episodic.yaml, started with
# --init RUN) on the demos' task (reach-v3 by default; `--set env.id=mpil/MetaWorld-<task>-v0` with the IL run of
# that task). The ProDMP is the IL model's (40 bases per coordinate, tau = the 6.25-s episode, alpha 25, alpha_x 2,
# width 2, absolute goal: --init checks every field), in the env's units (scales 1: 1 = 1 cm of the mocap target,
# or 1 finger-command unit). Context: the IL observation keys obs/state[4:7], obs/state[36:39] in that order.
# Controller: the reference's P-controller (env.pd: metaworld), through which the demos' desired/command gives
# the expert's actions. What protects the imitation (as box_push_il_tce_cpu.yaml, docs/rl.md): a small initial
# std (0.3 parameter units: a few mm of the hand target) and no entropy lower bound, the KL trust region relative
# to that covariance; budget and critic the CPU preset's (metaworld_tce_cpu.yaml: 16 episodes per iteration, a
# 64x2 critic, 20 epochs). From scratch: metaworld_tce_cpu.yaml, the same task, context and budget.
base: metaworld_tce_cpu.yaml
name: metaworld_il_tce_cpu
algo: tce
mp:
  num_basis: 40
  tau: 6.25
  alpha: 25.0
  alpha_phase: 2.0
  basis_width: 2.0
  relative_goal: false
policy:
  init_std: 0.3
projection:
  mean_bound: 0.05
  cov_bound: 5.0e-4
  entropy: none
