"""train.keep: best keeps the policy of the best evaluation during training (on the validation starts) as
checkpoints/best.pt, and mpil eval rl evaluates that one on the test starts; TCE's train.policy_start is refused
for the algorithms that would ignore it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from mpil.envs.seeds import TEST_BLOCK, VALIDATION_BLOCK, eval_seeds
from mpil.rl import trainer
from mpil.rl.config import load_rl_config
from mpil.rl.evaluate import compare_curves, evaluate_runs, load_run
from mpil.runs import load_checkpoint, read_metrics

BANDIT = Path(__file__).resolve().parents[1] / "configs" / "rl" / "bandit.yaml"


def test_the_best_evaluation_is_kept_and_evaluated(tmp_path: Path) -> None:
    # a learning rate at which the bandit's success goes up and down (seed 0): the last policy is not the best
    cfg = load_rl_config(BANDIT, ["train.progress=false", "train.iterations=8", "env.eval_every=1", "env.episodes=16",
                                  "env.eval_episodes=8", "train.keep=best", "train.lr=0.05"])
    run = trainer("tce")(cfg, tmp_path / "run")
    rows = [r for r in read_metrics(run) if r.get("eval_success") is not None]
    best = max(reversed(rows), key=lambda r: (r["eval_success"], r["eval_return"]))["iteration"]  # ties: the later
    assert best != rows[-1]["iteration"]
    kept, last = (load_checkpoint(run / "checkpoints" / f"{name}.pt") for name in ("best", "last"))
    assert kept["iteration"] == best and last["iteration"] == 8
    assert not torch.equal(kept["model"]["chol_raw"], last["model"]["chol_raw"])
    assert load_run(run).checkpoint["iteration"] == best
    summary = evaluate_runs([run], episodes=4)
    assert summary["checkpoints"] == [{"keep": "best", "iteration": best}]
    last_summary = evaluate_runs([run], tmp_path / "last", episodes=4, checkpoint="last")
    assert last_summary["checkpoints"] == [{"keep": "last", "iteration": 8}]
    # the curves with a reference line (e.g. the IL policy alone): a missing reference is named
    figure = compare_curves({"tce": run / "eval" / "summary.json"}, tmp_path / "curves.png",
                            {"reference": tmp_path / "last" / "summary.json"})
    assert figure.stat().st_size > 0
    with pytest.raises(ValueError, match="nowhere.json: no such summary"):
        compare_curves({"tce": run / "eval" / "summary.json"}, tmp_path / "c.png", {"ref": tmp_path / "nowhere.json"})
    # training evaluates on the validation block, the final numbers come from the test block
    assert not set(eval_seeds(64, VALIDATION_BLOCK)) & set(eval_seeds(64, TEST_BLOCK))


def test_policy_start_is_refused_where_it_would_do_nothing() -> None:
    with pytest.raises(ValueError, match="train.policy_start is TCE's critic warm-up; top_erl does not read it "
                                         r"\(TOP-ERL's is top_erl.policy_start\)"):
        load_rl_config(BANDIT.with_name("bandit_top_erl.yaml"), ["train.policy_start=5"])
    assert load_rl_config(BANDIT, ["train.policy_start=5"]).train.policy_start == 5
