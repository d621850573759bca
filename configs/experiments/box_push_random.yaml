# Issue 32, "fine-tuning must earn its place": the TCE / TOP-ERL box-pushing benchmark (random box and target,
# 2 s), dense and temporal-sparse reward. The episodic IL policy (configs/il/box_push_random_episodic.yaml, on
# 1,000 random-target demos: shared steps) alone, fine-tuned with TCE, TOP-ERL and BBRL, against TCE and TOP-ERL
# from scratch; 1 M env steps per run, seeds 0-2, every row through the operator's stiff PD (env.pd: teleop).
# Final: 100 mean-policy episodes per run on the evaluation seeds (mpil.envs.seeds: no demo's start), IQM over
# the seeds with 95 % stratified-bootstrap intervals; curves: the runs' evaluations against env steps.
#   mpil sweep run configs/experiments/box_push_random.yaml --jobs 2   # ~12 CPU hours: TCE / BBRL ~11 min a run,
#                                                                      # TOP-ERL ~40 min (one core each)
description: >
  IL -> RL on the box-pushing benchmark (random box and target): the IL policy alone, IL + TCE, IL + TOP-ERL,
  IL + BBRL, TCE and TOP-ERL from scratch; dense and temporal-sparse reward; 1 M env steps per run, seeds 0-2;
  100 mean-policy episodes of each final policy.
vars:
  demos: 1000
  il_epochs: 300
  episodes: 100
shared:
  demos: build-dataset box-push --target random --num-demos {demos} --workers 1 --quiet --out {out}
  il: >-
    train-il --config configs/il/box_push_random_episodic.yaml --set data.path={shared.demos}
    --set train.epochs={il_epochs} --set train.progress=false --out {out}
set: [train.progress=false]
cells:
  - list:
      name: [il_only_dense, il_only_sparse]
      set: [[train.iterations=0], [train.iterations=0, env.id=mpil/BoxPushingTemporalSparse-v0]]
    vars: {algo: tce, config: configs/rl/box_push_random_il_tce_cpu.yaml, init: [--init, "{shared.il}"]}
    grid: {seed: [0]}
  - list:
      name: [il_tce_dense, il_top_erl_dense, il_bbrl_dense, tce_scratch_dense, top_erl_scratch_dense]
      algo: [tce, top_erl, bbrl, tce, top_erl]
      config: [configs/rl/box_push_random_il_tce_cpu.yaml, configs/rl/box_push_random_il_top_erl_cpu.yaml,
               configs/rl/box_push_random_il_bbrl_cpu.yaml, configs/rl/box_push_random_scratch_tce_cpu.yaml,
               configs/rl/box_push_random_scratch_top_erl_cpu.yaml]
      init: [[--init, "{shared.il}"], [--init, "{shared.il}"], [--init, "{shared.il}"], [], []]
    grid: {seed: [0, 1, 2]}
  - list:
      name: [il_tce_sparse, il_top_erl_sparse, il_bbrl_sparse, tce_scratch_sparse, top_erl_scratch_sparse]
      algo: [tce, top_erl, bbrl, tce, top_erl]
      config: [configs/rl/box_push_random_il_tce_cpu.yaml, configs/rl/box_push_random_il_top_erl_cpu.yaml,
               configs/rl/box_push_random_il_bbrl_cpu.yaml, configs/rl/box_push_random_scratch_tce_cpu.yaml,
               configs/rl/box_push_random_scratch_top_erl_cpu.yaml]
      init: [[--init, "{shared.il}"], [--init, "{shared.il}"], [--init, "{shared.il}"], [], []]
    vars: {set: [env.id=mpil/BoxPushingTemporalSparse-v0]}
    grid: {seed: [0, 1, 2]}
steps:
  train: finetune --algo {algo} --config {config} {init} {set} --out {run}
  eval: eval rl {run} --episodes {episodes}
resources: {cpus: 1, time_min: 90, mem_gb: 4}
metrics:
  success: {file: "{run}/eval/summary.json", key: final.success.per_run.0, label: success}
  distance_cm: {file: "{run}/eval/summary.json", key: final.box_goal_pos_dist.per_run.0, scale: 100,
                label: distance (cm)}
  rotation_deg: {file: "{run}/eval/summary.json", key: final.box_goal_rot_dist.per_run.0, scale: 57.29577951308232,
                 label: rotation (°)}
  cross_dof: {file: "{run}/eval/summary.json", key: final.cross_dof_correlation.per_run.0,
              label: cross-DoF action corr.}
  env_steps: {file: "{run}/metrics.jsonl", key: env_steps, at: last, label: env steps}
tables:
  - name: box_push_random_dense
    title: IL -> RL, box pushing with random box and target, dense reward (100 mean-policy episodes per final policy)
    metrics: [env_steps, success, distance_cm, rotation_deg, cross_dof]
    stat: iqm
    groups: [il_only_dense, il_tce_dense, il_top_erl_dense, il_bbrl_dense, tce_scratch_dense, top_erl_scratch_dense]
    labels: &labels
      il_only_dense: IL only
      il_tce_dense: IL + TCE
      il_top_erl_dense: IL + TOP-ERL
      il_bbrl_dense: IL + BBRL
      tce_scratch_dense: TCE from scratch
      top_erl_scratch_dense: TOP-ERL from scratch
      il_only_sparse: IL only
      il_tce_sparse: IL + TCE
      il_top_erl_sparse: IL + TOP-ERL
      il_bbrl_sparse: IL + BBRL
      tce_scratch_sparse: TCE from scratch
      top_erl_scratch_sparse: TOP-ERL from scratch
  - name: box_push_random_sparse
    title: IL -> RL, box pushing with random box and target, temporal-sparse reward (100 mean-policy episodes)
    metrics: [env_steps, success, distance_cm, rotation_deg, cross_dof]
    stat: iqm
    groups: [il_only_sparse, il_tce_sparse, il_top_erl_sparse, il_bbrl_sparse, tce_scratch_sparse,
             top_erl_scratch_sparse]
    labels: *labels
figures:
  - name: box_push_random_dense_curves
    x: env_steps
    y: [eval_success, eval_box_goal_pos_dist]
    groups: [il_tce_dense, il_top_erl_dense, il_bbrl_dense, tce_scratch_dense, top_erl_scratch_dense]
    labels: *labels
  - name: box_push_random_sparse_curves
    x: env_steps
    y: [eval_success, eval_box_goal_pos_dist]
    groups: [il_tce_sparse, il_top_erl_sparse, il_bbrl_sparse, tce_scratch_sparse, top_erl_scratch_sparse]
    labels: *labels
smoke:
  vars: {demos: 30, il_epochs: 1, episodes: 2}
  set: [train.iterations=2, env.episodes=4, env.eval_episodes=2, env.eval_every=1, top_erl.critic_start=1,
        top_erl.policy_start=2, top_erl.batch_size=4, top_erl.critic_steps=1, top_erl.policy_steps=1]
  seeds: 1
  resources: {cpus: 1, time_min: 15}
