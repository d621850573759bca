# The tests' sweep (tests/test_sweep.py) and the first recipe of docs/guides/sweeps.md: two digit IL configs x
# two seeds, each cell a train and an eval step (a few seconds of CPU each), on a tiny digit set built once by a
# shared step. `mpil sweep run configs/experiments/smoke.yaml --smoke` runs it in about a minute on one core.
description: >
  Two digit IL configs (ProDMP and ProMP, pairwise NLL) x two seeds on 12 digits per class, 2 epochs
  (1 at the smoke size): the sweep machinery end to end, not a result.
vars:
  per_digit: 12
  epochs: 2
  samples: 4
shared:
  digits: build-dataset mnist --per-digit {per_digit} --workers 1 --quiet --out {out}
set: ["data.path={shared.digits}", "train.epochs={epochs}", train.batch_size=32, train.warmup_epochs=0,
      train.decay_epochs=0, train.progress=false]
cells:
  - grid:
      config: [configs/il/one_digit.yaml, configs/il/one_digit_promp.yaml]
      seed: [0, 1]
steps:
  train: train-il --config {config} {set} --out {run}
  eval: eval il {run} --samples {samples} --quiet
resources: {cpus: 1, time_min: 10}
metrics:
  rmse_px: {file: "{run}/eval/metrics.json", key: by_views.1.rmse_px, label: test RMSE px}
  endpoint_px: {file: "{run}/eval/metrics.json", key: by_views.1.endpoint_px, label: end point px}
  pairwise_nll: {file: "{run}/eval/metrics.json", key: by_views.1.pairwise_nll, label: pairwise NLL}
  valid_rmse: {file: "{run}/metrics.jsonl", key: valid_rmse, at: last, label: valid RMSE px}
  best_epoch: {file: "{run}/metrics.jsonl", key: valid_loss, at: argmin, label: best epoch}
tables:
  - name: digits
    title: Tiny digit sweep (test split, best checkpoint)
    metrics: [rmse_px, endpoint_px, pairwise_nll, valid_rmse, best_epoch]
    labels: {one_digit: ProDMP (one_digit), one_digit_promp: ProMP (one_digit_promp)}
    stat: mean
figures:
  - name: validation
    x: epoch
    y: [valid_rmse]
    title: validation RMSE (px)
smoke:
  vars: {epochs: 1}
