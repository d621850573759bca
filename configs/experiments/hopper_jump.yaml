# The hopper-jump tables of docs/rl.md ("Hopper jump, sparse reward": TCE vs BBRL; "TOP-ERL measured": TOP-ERL vs
# TCE): the CPU presets hopper_jump_sparse_{tce,bbrl,top_erl}_cpu.yaml as they are (320,000 env steps per run),
# seeds 0-2; final: 32 mean-policy episodes per run (`mpil eval rl --episodes 32`), IQM over the seeds with 95 %
# stratified-bootstrap intervals; curves: max height and return against env steps.
#   mpil sweep run configs/experiments/hopper_jump.yaml --jobs 2     # 9 runs x 1.5-9 min of one core
description: >
  Hopper jump with the sparse reward: TCE, BBRL and TOP-ERL CPU presets, seeds 0-2, 320,000 env steps each;
  32 mean-policy episodes of each final policy.
vars:
  episodes: 32
set: [train.progress=false]
cells:
  - list:
      name: [tce, bbrl, top_erl]
      algo: [tce, bbrl, top_erl]
      config: [configs/rl/hopper_jump_sparse_tce_cpu.yaml, configs/rl/hopper_jump_sparse_bbrl_cpu.yaml,
               configs/rl/hopper_jump_sparse_top_erl_cpu.yaml]
    grid: {seed: [0, 1, 2]}
steps:
  train: finetune --algo {algo} --config {config} {set} --out {run}
  eval: eval rl {run} --episodes {episodes}
resources: {cpus: 1, time_min: 60, mem_gb: 4}
metrics:
  max_height: {file: "{run}/eval/summary.json", key: final.max_height.per_run.0, label: max height (m)}
  return: {file: "{run}/eval/summary.json", key: final.return.per_run.0, label: return}
  landing_m: {file: "{run}/eval/summary.json", key: final.contact_dist.per_run.0,
              label: landing distance to the goal (m)}
  healthy: {file: "{run}/eval/summary.json", key: final.healthy.per_run.0, scale: 100, label: healthy at the end (%)}
  max_jerk: {file: "{run}/eval/summary.json", key: final.max_jerk.per_run.0, label: max jerk}
  mean_sq_jerk: {file: "{run}/eval/summary.json", key: final.mean_sq_jerk.per_run.0, label: mean sq. jerk}
  env_steps: {file: "{run}/metrics.jsonl", key: env_steps, at: last, label: env steps}
tables:
  - name: hopper_jump
    title: Hopper jump, sparse reward (32 mean-policy episodes per final policy)
    metrics: [env_steps, max_height, return, landing_m, healthy, max_jerk, mean_sq_jerk]
    stat: iqm
    labels:
      tce: TCE (with the reward shift)
      bbrl: BBRL
      top_erl: TOP-ERL
figures:
  - name: hopper_curves
    x: env_steps
    y: [eval_max_height, eval_return]
    labels: {tce: TCE, bbrl: BBRL, top_erl: TOP-ERL}
smoke:
  vars: {episodes: 2}
  # two iterations, TOP-ERL's critic and policy updating in the second (the configs' top_erl section is inert
  # for TCE and BBRL)
  set: [train.iterations=2, env.episodes=4, env.eval_episodes=2, env.eval_every=1, top_erl.critic_start=1,
        top_erl.policy_start=2, top_erl.batch_size=4, top_erl.critic_steps=1, top_erl.policy_steps=1]
  seeds: 1
  resources: {cpus: 1, time_min: 15}
