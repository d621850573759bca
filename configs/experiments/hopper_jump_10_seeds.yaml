# Issue 32, "hopper jump": the sparse-reward CPU presets of TCE and TOP-ERL over ten seeds (0-9), 320,000 env steps
# per run, to tell a seed that never leaves the floor (max height ~1.50 m, the standing height 1.4997 m) from
# the spread of the ones that jump. Final: 32 mean-policy episodes per run; IQM over the seeds with 95 %
# stratified-bootstrap intervals (the fraction of seeds above 1.51 m is read off results.json's per-seed values).
#   mpil sweep run configs/experiments/hopper_jump_10_seeds.yaml --jobs 2   # 20 runs: TCE ~3 min, TOP-ERL ~9 min
description: >
  Hopper jump with the sparse reward: the TCE and TOP-ERL CPU presets over seeds 0-9, 320,000 env steps each;
  32 mean-policy episodes of each final policy.
vars:
  episodes: 32
set: [train.progress=false]
cells:
  - list:
      name: [tce, top_erl]
      algo: [tce, top_erl]
      config: [configs/rl/hopper_jump_sparse_tce_cpu.yaml, configs/rl/hopper_jump_sparse_top_erl_cpu.yaml]
    grid: {seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
steps:
  train: finetune --algo {algo} --config {config} {set} --out {run}
  eval: eval rl {run} --episodes {episodes}
resources: {cpus: 1, time_min: 60, mem_gb: 4}
metrics:
  max_height: {file: "{run}/eval/summary.json", key: final.max_height.per_run.0, label: max height (m)}
  return: {file: "{run}/eval/summary.json", key: final.return.per_run.0, label: return}
  env_steps: {file: "{run}/metrics.jsonl", key: env_steps, at: last, label: env steps}
tables:
  - name: hopper_jump_10_seeds
    title: Hopper jump, sparse reward, ten seeds (32 mean-policy episodes per final policy)
    metrics: [env_steps, max_height, return]
    stat: iqm
    labels: {tce: TCE (with the reward shift), top_erl: TOP-ERL}
figures:
  - name: hopper_10_seeds_curves
    x: env_steps
    y: [eval_max_height]
    labels: {tce: TCE, top_erl: TOP-ERL}
smoke:
  vars: {episodes: 2}
  set: [train.iterations=2, env.episodes=4, env.eval_episodes=2, env.eval_every=1, top_erl.critic_start=1,
        top_erl.policy_start=2, top_erl.batch_size=4, top_erl.critic_steps=1, top_erl.policy_steps=1]
  seeds: 1
  resources: {cpus: 1, time_min: 15}
