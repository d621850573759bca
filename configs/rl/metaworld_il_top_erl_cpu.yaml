# IL -> RL (issue 30): TOP-ERL fine-tuning of the episodic IL policy (--init RUN), next to metaworld_il_tce_cpu.yaml:
# the IL model's ProDMP (40 bases, tau 6.25, alpha 25, alpha_x 2, width 2, absolute goal, scales 1), its context
# and the same protection of the imitation (initial std 0.3, no entropy lower bound, KL bounds 0.05 / 0.0005);
# TOP-ERL's own settings the CPU preset's (metaworld_top_erl_cpu.yaml), whose warm-up (policy updates from
# iteration 5) leaves the IL policy as it is until the critic has seen 40 episodes. Not run in the pilot.
base: metaworld_top_erl_cpu.yaml
name: metaworld_il_top_erl_cpu
algo: top_erl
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
