# The 5-seed box-pushing tables of docs/il.md on the default demo set ("box pushing on the default set (180
# training demos) over 5 seeds" and its baselines): every config as it is, 5 training seeds x 100 closed-loop
# rollouts per mode (the test-split starts, then fresh seeds); mean ± std over seeds.
#   mpil sweep run configs/experiments/box_push_180.yaml --jobs 2
description: >
  Box pushing (Table 3.2 layout) on the default set (225 demos, 180 for training): every model's config as it
  is, 5 training seeds (1234-1238) x 100 closed-loop rollouts per execution mode; mean ± std over seeds.
vars:
  demos: 225
  rollouts: 100
shared:
  box_push: build-dataset box-push --num-demos {demos} --workers 1 --quiet --out {out}
set: ["data.path={shared.box_push}", train.progress=false]
cells:
  - grid:
      config: [configs/il/box_push.yaml, configs/il/box_push_cnmp.yaml, configs/il/box_push_promp.yaml,
               configs/il/box_push_noreplan.yaml, configs/il/box_push_bc.yaml]
      seed: [1234, 1235, 1236, 1237, 1238]
steps:
  train: train-il --config {config} {set} --out {run}
  eval: eval il {run} --rollouts {rollouts} --workers 1 --quiet
resources: {cpus: 1, time_min: 180, mem_gb: 4}
metrics:
  mean_x_mm: {file: "{run}/eval/closed_loop.json", key: modes.mean.x_mm.0, label: x (mm)}
  mean_y_mm: {file: "{run}/eval/closed_loop.json", key: modes.mean.y_mm.0, label: y (mm)}
  mean_yaw_deg: {file: "{run}/eval/closed_loop.json", key: modes.mean.yaw_deg.0, label: yaw (deg)}
  mean_success: {file: "{run}/eval/closed_loop.json", key: modes.mean.success_rate, scale: 100, label: success (%)}
  mean_asa: {file: "{run}/eval/closed_loop.json", key: modes.mean.asa.0, label: ASA (m²/s⁴)}
  mean_jump_mm: {file: "{run}/eval/closed_loop.json", key: modes.mean.max_pos_jump.0, scale: 1000, label: jump (mm)}
  sample_x_mm: {file: "{run}/eval/closed_loop.json", key: modes.sample.x_mm.0, label: x (mm)}
  sample_y_mm: {file: "{run}/eval/closed_loop.json", key: modes.sample.y_mm.0, label: y (mm)}
  sample_yaw_deg: {file: "{run}/eval/closed_loop.json", key: modes.sample.yaw_deg.0, label: yaw (deg)}
  sample_success: {file: "{run}/eval/closed_loop.json", key: modes.sample.success_rate, scale: 100, label: success (%)}
  sample_asa: {file: "{run}/eval/closed_loop.json", key: modes.sample.asa.0, label: ASA (m²/s⁴)}
  sample_jump_mm: {file: "{run}/eval/closed_loop.json", key: modes.sample.max_pos_jump.0, scale: 1000, label: jump (mm)}
tables:
  - name: box_push_180_mean
    title: Box pushing, 180 training demos, mean execution
    metrics: [mean_x_mm, mean_y_mm, mean_yaw_deg, mean_success, mean_asa, mean_jump_mm]
    stat: mean
    labels: &labels
      box_push: ProDMP (replan 0.5 s)
      box_push_cnmp: CNMP (replan 0.5 s)
      box_push_promp: ProMP (replan 0.5 s)
      box_push_noreplan: ProDMP, no replanning
      box_push_bc: per-step BC
  - name: box_push_180_sample
    title: Box pushing, 180 training demos, sampled execution
    metrics: [sample_x_mm, sample_y_mm, sample_yaw_deg, sample_success, sample_asa, sample_jump_mm]
    groups: [box_push, box_push_cnmp, box_push_promp, box_push_noreplan]
    stat: mean
    labels: *labels
smoke:
  vars: {demos: 30, rollouts: 2}
  set: [train.epochs=1]
  seeds: 1
  resources: {cpus: 1, time_min: 15}
