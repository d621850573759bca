# "Imitation -> RL on the demos' task" of docs/rl.md, the headline rows: the box-push IL episodic policy
# (configs/il/box_push_episodic.yaml, trained once on the default demo set: shared steps) fine-tuned with TCE and
# TOP-ERL on mpil/BoxPushingFixedTarget-v0, against both from scratch, 120,000 env steps, seeds 0-2; the IL
# policy alone is the run with 0 iterations. Final: 100 mean-policy episodes per run (`mpil eval rl`), IQM over
# the seeds with 95 % stratified-bootstrap intervals; curves: the runs' evaluations against env steps.
#   mpil sweep run configs/experiments/il_rl_fixed_target.yaml --jobs 2     # 13 runs x 2-6 min of one core
description: >
  IL -> RL on the fixed-target box pushing: the IL policy alone, IL + TCE, IL + TOP-ERL, TCE and TOP-ERL from
  scratch; 120,000 env steps per run, seeds 0-2; 100 mean-policy episodes of each final policy.
vars:
  demos: 225
  il_epochs: 600
  episodes: 100
shared:
  box_push: build-dataset box-push --num-demos {demos} --workers 1 --quiet --out {out}
  bp_episodic: >-
    train-il --config configs/il/box_push_episodic.yaml --set data.path={shared.box_push}
    --set train.epochs={il_epochs} --set train.progress=false --out {out}
set: [train.progress=false]
cells:
  - vars: {name: il_only, algo: tce, config: configs/rl/box_push_il_tce_cpu.yaml, init: [--init, "{shared.bp_episodic}"],
           set: [train.iterations=0]}
    grid: {seed: [0]}
  - list:
      name: [il_tce, il_top_erl, tce_scratch, top_erl_scratch]
      algo: [tce, top_erl, tce, top_erl]
      config: [configs/rl/box_push_il_tce_cpu.yaml, configs/rl/box_push_il_top_erl_cpu.yaml,
               configs/rl/box_push_il_scratch_tce_cpu.yaml, configs/rl/box_push_il_scratch_top_erl_cpu.yaml]
      init: [[--init, "{shared.bp_episodic}"], [--init, "{shared.bp_episodic}"], [], []]
    grid: {seed: [0, 1, 2]}
steps:
  train: finetune --algo {algo} --config {config} {init} {set} --out {run}
  eval: eval rl {run} --episodes {episodes}
resources: {cpus: 1, time_min: 60, mem_gb: 4}
metrics:
  success: {file: "{run}/eval/summary.json", key: final.success.per_run.0, label: success}
  distance_cm: {file: "{run}/eval/summary.json", key: final.box_goal_pos_dist.per_run.0, scale: 100,
                label: distance (cm)}
  rotation_deg: {file: "{run}/eval/summary.json", key: final.box_goal_rot_dist.per_run.0, scale: 57.29577951308232,
                 label: rotation (°)}
  max_jerk: {file: "{run}/eval/summary.json", key: final.max_jerk.per_run.0, label: max jerk}
  mean_sq_jerk: {file: "{run}/eval/summary.json", key: final.mean_sq_jerk.per_run.0, label: mean sq. jerk}
  dimensionless_jerk: {file: "{run}/eval/summary.json", key: final.dimensionless_jerk.per_run.0,
                       label: dimensionless jerk}
  env_steps: {file: "{run}/metrics.jsonl", key: env_steps, at: last, label: env steps}
tables:
  - name: il_rl_fixed_target
    title: IL -> RL, box pushing with a fixed target (100 mean-policy episodes per final policy)
    metrics: [env_steps, success, distance_cm, rotation_deg, max_jerk, mean_sq_jerk, dimensionless_jerk]
    stat: iqm
    labels:
      il_only: IL only
      il_tce: IL + TCE
      il_top_erl: IL + TOP-ERL
      tce_scratch: TCE from scratch
      top_erl_scratch: TOP-ERL from scratch
figures:
  - name: il_rl_curves
    x: env_steps
    y: [eval_success, eval_box_goal_pos_dist]
    groups: [il_tce, il_top_erl, tce_scratch, top_erl_scratch]
    labels: {il_tce: IL + TCE, il_top_erl: IL + TOP-ERL, tce_scratch: TCE, top_erl_scratch: TOP-ERL}
smoke:
  vars: {demos: 30, il_epochs: 1, episodes: 2}
  # two iterations, TOP-ERL's critic and policy updating in the second (the configs' top_erl section is inert
  # for TCE and BBRL)
  set: [train.iterations=2, env.episodes=4, env.eval_episodes=2, env.eval_every=1, top_erl.critic_start=1,
        top_erl.policy_start=2, top_erl.batch_size=4, top_erl.critic_steps=1, top_erl.policy_steps=1]
  seeds: 1
  resources: {cpus: 1, time_min: 15}
