# Table 3.3 of docs/il.md ("picking with a shift", the dissertation's joint space): configs/il/pick.yaml (a 1 s
# 7-DoF joint ProDMP replanned every 0.2 s, 3 x 512 layers, 80 epochs) on a 500-demo build, 3 training seeds x
# 100 picks (the 50 test-split starts, then 50 fresh seeds) per execution mode.
#   mpil sweep run configs/experiments/pick.yaml --jobs 2       # 3 runs x ~30 min of one core
description: >
  Picking with a shift (Table 3.3 layout), joint space: configs/il/pick.yaml on 500 demos, seeds 1234-1236,
  100 closed-loop picks per execution mode; mean ± std over seeds, each seed's value in brackets.
vars:
  demos: 500
  rollouts: 100
shared:
  pick500: build-dataset pick --num-demos {demos} --workers 1 --quiet --out {out}
set: ["data.path={shared.pick500}", train.progress=false]
cells:
  - grid:
      config: [configs/il/pick.yaml]
      seed: [1234, 1235, 1236]
steps:
  train: train-il --config {config} {set} --out {run}
  eval: eval il {run} --rollouts {rollouts} --workers 1 --quiet
resources: {cpus: 1, time_min: 120, mem_gb: 4}
metrics:
  mean_success: {file: "{run}/eval/closed_loop.json", key: modes.mean.success_rate, scale: 100, label: success mean (%)}
  sample_success: {file: "{run}/eval/closed_loop.json", key: modes.sample.success_rate, scale: 100,
                   label: success sample (%)}
  mean_final_cm: {file: "{run}/eval/closed_loop.json", key: modes.mean.final_dist_cm.0, label: final TCP-cube mean (cm)}
  sample_final_cm: {file: "{run}/eval/closed_loop.json", key: modes.sample.final_dist_cm.0,
                    label: final TCP-cube sample (cm)}
  mean_closest_cm: {file: "{run}/eval/closed_loop.json", key: modes.mean.closest_cm.0, label: closest mean (cm)}
  shift_cm: {file: "{run}/eval/closed_loop.json", key: modes.mean.shift_cm.0, label: shift (cm)}
  mean_asa: {file: "{run}/eval/closed_loop.json", key: modes.mean.asa.0, label: ASA mean (rad²/s⁴)}
  sample_asa: {file: "{run}/eval/closed_loop.json", key: modes.sample.asa.0, label: ASA sample (rad²/s⁴)}
  best_epoch: {file: "{run}/metrics.jsonl", key: valid_loss, at: argmin, label: best epoch}
tables:
  - name: pick
    title: Table 3.3, picking with a shift, joint space, 3 seeds
    metrics: [mean_success, sample_success, mean_final_cm, sample_final_cm, mean_closest_cm, shift_cm, mean_asa,
              sample_asa, best_epoch]
    stat: mean
    labels: {pick: ProDMP joint space (`configs/il/pick.yaml`)}
smoke:
  vars: {demos: 20, rollouts: 2}
  set: [train.epochs=1, train.warmup_epochs=0, train.decay_epochs=0]
  seeds: 1
  resources: {cpus: 1, time_min: 15}
