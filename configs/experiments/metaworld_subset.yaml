# Issue 30's Meta-World subset: IL -> RL against RL from scratch on 5 MT50 tasks, 3 seeds each. Easy: reach-v3,
# button-press-v3, pick-place-v3; hard for episodic RL: hammer-v3 and disassemble-v3, the tasks the dissertation
# names as those with "a significant fraction of unsuccessful seeds" for TCE (App. B.1.2, about the per-task curves
# of Figs. B.1/B.2); all 5 have experts that hold success to the last step on MuJoCo 4.0.1 (3/3 in the stored
# bench, docs/results/metaworld.md), so their demos pass the papers' filter. Per task (shared steps): 100 expert
# demos and the episodic IL policy (configs/il/metaworld_episodic.yaml); per task the cells IL only (0 iterations),
# IL + TCE, IL + TOP-ERL, TCE and TOP-ERL from scratch (the CPU presets configs/rl/metaworld_*_cpu.yaml), seeds
# 0-2, 480,000 env steps per run (60 TCE iterations of 16 episodes, 120 TOP-ERL iterations of 8; target <= 500 k).
# Final: 100 mean-policy episodes per run on fresh contexts (`mpil eval rl`), IQM over the seeds with 95 %
# stratified-bootstrap intervals per task and method; the subset's IQM over tasks x seeds is computed from
# results.json (per_seed). Targets (issue 30): IL + RL >= 98 % IQM over the subset; >= IL + 10 points on every task
# where IL alone is < 95 %.
#   mpil sweep run configs/experiments/metaworld_subset.yaml --jobs 2     # 65 runs of ~10-40 min of one core
description: >
  Meta-World subset (reach, button-press, pick-place, hammer, disassemble): the episodic IL policy alone, IL + TCE,
  IL + TOP-ERL, TCE and TOP-ERL from scratch; 480,000 env steps per run, seeds 0-2; 100 mean-policy episodes of
  each final policy.
vars:
  demos: 100
  il_epochs: 600
  episodes: 100
  tce_iters: 60
  top_erl_iters: 120
shared:
  reach_demos: build-dataset metaworld --task reach-v3 --num-demos {demos} --workers 1 --quiet --out {out}
  reach_il: >-
    train-il --config configs/il/metaworld_episodic.yaml --set data.path={shared.reach_demos}
    --set train.epochs={il_epochs} --set train.threads=1 --set train.progress=false --out {out}
  button_press_demos: build-dataset metaworld --task button-press-v3 --num-demos {demos} --workers 1 --quiet --out {out}
  button_press_il: >-
    train-il --config configs/il/metaworld_episodic.yaml --set data.path={shared.button_press_demos}
    --set train.epochs={il_epochs} --set train.threads=1 --set train.progress=false --out {out}
  pick_place_demos: build-dataset metaworld --task pick-place-v3 --num-demos {demos} --workers 1 --quiet --out {out}
  pick_place_il: >-
    train-il --config configs/il/metaworld_episodic.yaml --set data.path={shared.pick_place_demos}
    --set train.epochs={il_epochs} --set train.threads=1 --set train.progress=false --out {out}
  hammer_demos: build-dataset metaworld --task hammer-v3 --num-demos {demos} --workers 1 --quiet --out {out}
  hammer_il: >-
    train-il --config configs/il/metaworld_episodic.yaml --set data.path={shared.hammer_demos}
    --set train.epochs={il_epochs} --set train.threads=1 --set train.progress=false --out {out}
  disassemble_demos: build-dataset metaworld --task disassemble-v3 --num-demos {demos} --workers 1 --quiet --out {out}
  disassemble_il: >-
    train-il --config configs/il/metaworld_episodic.yaml --set data.path={shared.disassemble_demos}
    --set train.epochs={il_epochs} --set train.threads=1 --set train.progress=false --out {out}
set: [train.progress=false, train.threads=1]
cells:
  - vars: {name: reach_il_only, algo: tce, config: configs/rl/metaworld_il_tce_cpu.yaml,
           init: [--init, "{shared.reach_il}"], set: [env.id=mpil/MetaWorld-reach-v3-v0, train.iterations=0]}
    grid: {seed: [0]}
  - vars: {set: [env.id=mpil/MetaWorld-reach-v3-v0, "train.iterations={tce_iters}", "train.decay_iterations={tce_iters}"]}
    list:
      name: [reach_il_tce, reach_tce]
      algo: [tce, tce]
      config: [configs/rl/metaworld_il_tce_cpu.yaml, configs/rl/metaworld_tce_cpu.yaml]
      init: [[--init, "{shared.reach_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {set: [env.id=mpil/MetaWorld-reach-v3-v0, "train.iterations={top_erl_iters}"]}
    list:
      name: [reach_il_top_erl, reach_top_erl]
      algo: [top_erl, top_erl]
      config: [configs/rl/metaworld_il_top_erl_cpu.yaml, configs/rl/metaworld_top_erl_cpu.yaml]
      init: [[--init, "{shared.reach_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {name: button_press_il_only, algo: tce, config: configs/rl/metaworld_il_tce_cpu.yaml,
           init: [--init, "{shared.button_press_il}"], set: [env.id=mpil/MetaWorld-button-press-v3-v0, train.iterations=0]}
    grid: {seed: [0]}
  - vars: {set: [env.id=mpil/MetaWorld-button-press-v3-v0, "train.iterations={tce_iters}", "train.decay_iterations={tce_iters}"]}
    list:
      name: [button_press_il_tce, button_press_tce]
      algo: [tce, tce]
      config: [configs/rl/metaworld_il_tce_cpu.yaml, configs/rl/metaworld_tce_cpu.yaml]
      init: [[--init, "{shared.button_press_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {set: [env.id=mpil/MetaWorld-button-press-v3-v0, "train.iterations={top_erl_iters}"]}
    list:
      name: [button_press_il_top_erl, button_press_top_erl]
      algo: [top_erl, top_erl]
      config: [configs/rl/metaworld_il_top_erl_cpu.yaml, configs/rl/metaworld_top_erl_cpu.yaml]
      init: [[--init, "{shared.button_press_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {name: pick_place_il_only, algo: tce, config: configs/rl/metaworld_il_tce_cpu.yaml,
           init: [--init, "{shared.pick_place_il}"], set: [env.id=mpil/MetaWorld-pick-place-v3-v0, train.iterations=0]}
    grid: {seed: [0]}
  - vars: {set: [env.id=mpil/MetaWorld-pick-place-v3-v0, "train.iterations={tce_iters}", "train.decay_iterations={tce_iters}"]}
    list:
      name: [pick_place_il_tce, pick_place_tce]
      algo: [tce, tce]
      config: [configs/rl/metaworld_il_tce_cpu.yaml, configs/rl/metaworld_tce_cpu.yaml]
      init: [[--init, "{shared.pick_place_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {set: [env.id=mpil/MetaWorld-pick-place-v3-v0, "train.iterations={top_erl_iters}"]}
    list:
      name: [pick_place_il_top_erl, pick_place_top_erl]
      algo: [top_erl, top_erl]
      config: [configs/rl/metaworld_il_top_erl_cpu.yaml, configs/rl/metaworld_top_erl_cpu.yaml]
      init: [[--init, "{shared.pick_place_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {name: hammer_il_only, algo: tce, config: configs/rl/metaworld_il_tce_cpu.yaml,
           init: [--init, "{shared.hammer_il}"], set: [env.id=mpil/MetaWorld-hammer-v3-v0, train.iterations=0]}
    grid: {seed: [0]}
  - vars: {set: [env.id=mpil/MetaWorld-hammer-v3-v0, "train.iterations={tce_iters}", "train.decay_iterations={tce_iters}"]}
    list:
      name: [hammer_il_tce, hammer_tce]
      algo: [tce, tce]
      config: [configs/rl/metaworld_il_tce_cpu.yaml, configs/rl/metaworld_tce_cpu.yaml]
      init: [[--init, "{shared.hammer_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {set: [env.id=mpil/MetaWorld-hammer-v3-v0, "train.iterations={top_erl_iters}"]}
    list:
      name: [hammer_il_top_erl, hammer_top_erl]
      algo: [top_erl, top_erl]
      config: [configs/rl/metaworld_il_top_erl_cpu.yaml, configs/rl/metaworld_top_erl_cpu.yaml]
      init: [[--init, "{shared.hammer_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {name: disassemble_il_only, algo: tce, config: configs/rl/metaworld_il_tce_cpu.yaml,
           init: [--init, "{shared.disassemble_il}"], set: [env.id=mpil/MetaWorld-disassemble-v3-v0, train.iterations=0]}
    grid: {seed: [0]}
  - vars: {set: [env.id=mpil/MetaWorld-disassemble-v3-v0, "train.iterations={tce_iters}", "train.decay_iterations={tce_iters}"]}
    list:
      name: [disassemble_il_tce, disassemble_tce]
      algo: [tce, tce]
      config: [configs/rl/metaworld_il_tce_cpu.yaml, configs/rl/metaworld_tce_cpu.yaml]
      init: [[--init, "{shared.disassemble_il}"], []]
    grid: {seed: [0, 1, 2]}
  - vars: {set: [env.id=mpil/MetaWorld-disassemble-v3-v0, "train.iterations={top_erl_iters}"]}
    list:
      name: [disassemble_il_top_erl, disassemble_top_erl]
      algo: [top_erl, top_erl]
      config: [configs/rl/metaworld_il_top_erl_cpu.yaml, configs/rl/metaworld_top_erl_cpu.yaml]
      init: [[--init, "{shared.disassemble_il}"], []]
    grid: {seed: [0, 1, 2]}
steps:
  train: finetune --algo {algo} --config {config} {init} {set} --out {run}
  eval: eval rl {run} --episodes {episodes}
resources: {cpus: 1, time_min: 120, mem_gb: 4}
metrics:
  success: {file: "{run}/eval/summary.json", key: final.success.per_run.0, scale: 100, label: success (%)}
  return: {file: "{run}/eval/summary.json", key: final.return.per_run.0, label: return}
  env_steps: {file: "{run}/metrics.jsonl", key: env_steps, at: last, label: env steps}
tables:
  - name: metaworld_subset
    title: Meta-World subset, IL -> RL (100 mean-policy episodes per final policy, fresh contexts)
    metrics: [env_steps, success, return]
    stat: iqm
    labels:
      reach_il_only: reach IL only
      reach_il_tce: reach IL + TCE
      reach_il_top_erl: reach IL + TOP-ERL
      reach_tce: reach TCE
      reach_top_erl: reach TOP-ERL
      button_press_il_only: button-press IL only
      button_press_il_tce: button-press IL + TCE
      button_press_il_top_erl: button-press IL + TOP-ERL
      button_press_tce: button-press TCE
      button_press_top_erl: button-press TOP-ERL
      pick_place_il_only: pick-place IL only
      pick_place_il_tce: pick-place IL + TCE
      pick_place_il_top_erl: pick-place IL + TOP-ERL
      pick_place_tce: pick-place TCE
      pick_place_top_erl: pick-place TOP-ERL
      hammer_il_only: hammer IL only
      hammer_il_tce: hammer IL + TCE
      hammer_il_top_erl: hammer IL + TOP-ERL
      hammer_tce: hammer TCE
      hammer_top_erl: hammer TOP-ERL
      disassemble_il_only: disassemble IL only
      disassemble_il_tce: disassemble IL + TCE
      disassemble_il_top_erl: disassemble IL + TOP-ERL
      disassemble_tce: disassemble TCE
      disassemble_top_erl: disassemble TOP-ERL
figures:
  - name: metaworld_curves
    x: env_steps
    y: [eval_success]
smoke:
  vars: {demos: 8, il_epochs: 1, episodes: 2, tce_iters: 2, top_erl_iters: 2}
  # two iterations, TOP-ERL's critic and policy updating in the second (the configs' top_erl section is inert
  # for TCE)
  set: [env.episodes=4, env.eval_episodes=2, env.eval_every=1, critic.epochs=1, train.epochs=1,
        top_erl.critic_start=1, top_erl.policy_start=2, top_erl.batch_size=4, top_erl.critic_steps=1,
        top_erl.policy_steps=1]
  seeds: 1
  resources: {cpus: 1, time_min: 15}
