# The digit seed table of docs/il.md ("One clean image (Fig. 3.6)": ProDMP, ProMP, CNMP, NN-DMP, ProDMP+MSE, the
# 10-minute recipe of each config as it is, 3 training seeds, test split, best checkpoint by validation loss;
# mean ± std over the seeds). Was: a shell loop over configs and seeds and a Python snippet.
#   mpil sweep run configs/experiments/digit_seeds.yaml --jobs 2      # ~15 runs x 10-30 min of one core
description: >
  One clean image -> trajectory (Fig. 3.6) on the default digit set (2,000 per digit): each model's config as
  it is (50 epochs), seeds 1234-1236; test split, best checkpoint, one view; mean ± std over the seeds.
vars:
  per_digit: 2000
shared:
  digits: build-dataset mnist --per-digit {per_digit} --workers 1 --quiet --out {out}
set: ["data.path={shared.digits}", train.progress=false]
cells:
  - grid:
      config: [configs/il/one_digit.yaml, configs/il/one_digit_promp.yaml, configs/il/one_digit_cnmp.yaml,
               configs/il/one_digit_nn_dmp.yaml, configs/il/one_digit_prodmp_mse.yaml]
      seed: [1234, 1235, 1236]
steps:
  train: train-il --config {config} {set} --out {run}
  eval: eval il {run} --quiet
resources: {cpus: 1, time_min: 120, mem_gb: 4}
metrics:
  epoch_1px: {file: "{run}/metrics.jsonl", key: valid_rmse, below: 1.0, x: epoch, label: valid RMSE ≤ 1 px at epoch}
  rmse_px: {file: "{run}/eval/metrics.json", key: by_views.1.rmse_px, label: test RMSE px}
  endpoint_px: {file: "{run}/eval/metrics.json", key: by_views.1.endpoint_px, label: end point px}
  pairwise_nll: {file: "{run}/eval/metrics.json", key: by_views.1.pairwise_nll, label: pairwise NLL}
  trajectory_nll: {file: "{run}/eval/metrics.json", key: by_views.1.trajectory_nll, label: trajectory NLL}
  asa_ratio: {file: "{run}/eval/metrics.json", key: by_views.1.sample_asa_ratio, label: sample ASA / data}
  corr_gap: {file: "{run}/eval/metrics.json", key: by_views.1.corr_gap, label: corr gap}
tables:
  - name: digit_seeds
    title: One clean image (Fig. 3.6), 3 seeds
    metrics: [epoch_1px, rmse_px, endpoint_px, pairwise_nll, trajectory_nll, asa_ratio, corr_gap]
    stat: mean
    labels:
      one_digit: ProDMP, pairwise NLL (`one_digit`)
      one_digit_promp: ProMP, pairwise NLL (`one_digit_promp`)
      one_digit_cnmp: CNMP, per-step NLL (`one_digit_cnmp`)
      one_digit_nn_dmp: NN-DMP, Euler, MSE (`one_digit_nn_dmp`)
      one_digit_prodmp_mse: ProDMP + MSE (`one_digit_prodmp_mse`)
figures:
  - {name: digit_valid_rmse, x: epoch, y: [valid_rmse], title: validation RMSE (px)}
smoke:
  vars: {per_digit: 12}
  set: [train.epochs=1, train.batch_size=32, train.warmup_epochs=0, train.decay_epochs=0]
  seeds: 1
  resources: {cpus: 1, time_min: 10}
