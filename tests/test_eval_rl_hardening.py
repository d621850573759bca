"""`mpil eval rl` and RL checkpoints on edited, mixed and broken run folders (issue 27, part 2).

* the checkpoint's own config builds the env and policy; an edited config.yaml is refused naming the fields;
* runs of different configurations, or one run twice, are refused naming the runs and the differing keys;
* bad folders (edited architecture, broken YAML, an IL run, a truncated metrics.jsonl) are one error line;
* a run fine-tuned from an IL run evaluates and resumes with the IL folder replaced or deleted.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
import yaml

from cli.main import main
from mpil.models.config import ModelConfig, build_model
from mpil.policies import POLICY_FILE, ActionSpace, ObservationProcessor, TrajectoryPolicy
from mpil.rl import trainer
from mpil.rl.config import load_rl_config
from mpil.rl.evaluate import evaluate_runs
from mpil.runs import load_checkpoint, read_metrics, save_checkpoint

ROOT = Path(__file__).resolve().parents[1]
BANDIT = ROOT / "configs" / "rl" / "bandit.yaml"
TINY = ("train.progress=false", "train.iterations=2", "env.episodes=8", "env.eval_episodes=8", "env.eval_every=1",
        "train.epochs=2", "critic.epochs=2")


def bandit_config(*overrides: str):
    return load_rl_config(BANDIT, [*TINY, *overrides])


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Tiny bandit runs: TCE seeds 0 and 1, BBRL seed 0, TCE seed 0 with one iteration more."""
    root = tmp_path_factory.mktemp("rl")
    return {"tce0": trainer("tce")(bandit_config(), root / "tce0"),
            "tce1": trainer("tce")(bandit_config("train.seed=1"), root / "tce1"),
            "bbrl0": trainer("bbrl")(bandit_config("algo=bbrl"), root / "bbrl0"),
            "tce0_long": trainer("tce")(bandit_config("train.iterations=3"), root / "tce0_long")}


def copy_run(run: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(run, tmp_path / run.name))


def edit_config(run: Path, key: str, value: object) -> None:
    path = run / "config.yaml"
    tree = yaml.safe_load(path.read_text())
    section, leaf = key.split(".")
    tree[section][leaf] = value
    path.write_text(yaml.safe_dump(tree, sort_keys=False))


def one_error_line(capsys, args: list[str], *needles: str) -> str:
    """Run the CLI in-process: exit status 1 and one `mpil: error:` line holding every needle."""
    assert main(args) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mpil: error: "), err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def eval_args(*runs: Path, out: Path) -> list[str]:
    return ["eval", "rl", *map(str, runs), "--episodes", "4", "--out", str(out)]


# -- item 2: the checkpoint's config is the truth ---------------------------------------------------------------
def test_the_checkpoint_holds_the_resolved_config(runs) -> None:
    ckpt = load_checkpoint(runs["tce0"] / "checkpoints" / "last.pt")
    assert ckpt["config"] == yaml.safe_load((runs["tce0"] / "config.yaml").read_text())
    assert ckpt["config"]["algo"] == "tce" and ckpt["config"]["mp"]["tau"] == 1.0


def test_eval_rl_refuses_a_config_yaml_that_differs_from_the_checkpoint(runs, tmp_path, capsys) -> None:
    run = copy_run(runs["tce0"], tmp_path)
    edit_config(run, "mp.tau", 0.5)
    edit_config(run, "env.workers", 3)  # bookkeeping: not named
    err = one_error_line(capsys, eval_args(run, out=tmp_path / "eval"), f"{run / 'config.yaml'}", "mp.tau")
    assert "env.workers" not in err and not (tmp_path / "eval").exists()


def test_eval_rl_builds_env_and_policy_from_the_checkpoint(runs, tmp_path) -> None:
    run = copy_run(runs["tce0"], tmp_path)
    (run / "config.yaml").unlink()  # the checkpoint alone says what to build
    expected = evaluate_runs([runs["tce0"]], tmp_path / "a", episodes=4)["final"]
    assert evaluate_runs([run], tmp_path / "b", episodes=4)["final"] == expected


def test_a_run_of_an_earlier_release_evaluates_and_does_not_resume(runs, tmp_path, capsys) -> None:
    """A run folder whose config (config.yaml and the checkpoint's) names keys renamed since evaluates as before;
    resuming it is refused in one line naming them."""
    run = copy_run(runs["tce0"], tmp_path)
    last = run / "checkpoints" / "last.pt"
    ckpt = load_checkpoint(last)
    earlier = {"final_lr_fraction": "lr_final_factor", "decay_iterations": "lr_decay_iterations"}
    old = {**ckpt["config"], "train": {earlier.get(k, k): v for k, v in ckpt["config"]["train"].items()}}
    save_checkpoint(last, {**ckpt, "config": old})
    (run / "config.yaml").write_text(yaml.safe_dump(old, sort_keys=False))
    expected = evaluate_runs([runs["tce0"]], tmp_path / "a", episodes=4)["final"]
    assert evaluate_runs([run], tmp_path / "b", episodes=4)["final"] == expected
    sets = [word for item in TINY for word in ("--set", item)]
    one_error_line(capsys, ["finetune", "--config", str(BANDIT), "--out", str(run), *sets],
                   f"{run} holds a run of an earlier release (its config.yaml names train.lr_final_factor, "
                   "train.lr_decay_iterations, renamed since)", "does not resume")


# -- item 3: one configuration, distinct runs --------------------------------------------------------------------
@pytest.mark.parametrize(("other", "key"), [("bbrl0", "algo"), ("tce0_long", "train.iterations")])
def test_eval_rl_refuses_runs_of_different_configurations(runs, tmp_path, capsys, other: str, key: str) -> None:
    one_error_line(capsys, eval_args(runs["tce0"], runs[other], out=tmp_path / "eval"), str(runs["tce0"]),
                   str(runs[other]), "not seeds of one configuration", key)


def test_eval_rl_refuses_the_same_run_twice(runs, tmp_path, capsys) -> None:
    run = runs["tce0"]
    same = run.parent / ".." / run.parent.name / run.name
    one_error_line(capsys, eval_args(run, run, run, out=tmp_path / "eval"), str(run), "same run")
    one_error_line(capsys, eval_args(run, same, out=tmp_path / "eval"), str(same), "same run")
    copy = copy_run(run, tmp_path)  # another folder, but the same seed: not a second sample
    one_error_line(capsys, eval_args(run, copy, out=tmp_path / "eval"), str(copy), "train.seed")


def test_eval_rl_takes_seeds_of_one_configuration(runs, tmp_path) -> None:
    summary = evaluate_runs([runs["tce0"], runs["tce1"]], tmp_path / "eval", episodes=4)
    assert len(summary["final"]["success"]["per_run"]) == 2 and summary["env_steps"] == 2 * 8 * 25


# -- item 12: bad folders are one line -----------------------------------------------------------------------------
def test_an_edited_architecture_is_one_line(runs, tmp_path, capsys) -> None:
    run = copy_run(runs["tce0"], tmp_path)
    edit_config(run, "policy.hidden", [16])
    one_error_line(capsys, eval_args(run, out=tmp_path / "eval"), str(run / "config.yaml"), "policy.hidden")
    # a checkpoint from before the config was stored in it: the weights do not fit what config.yaml builds
    last = run / "checkpoints" / "last.pt"
    ckpt = load_checkpoint(last)
    del ckpt["config"], ckpt["il_model"]
    save_checkpoint(last, ckpt)
    one_error_line(capsys, eval_args(run, out=tmp_path / "eval"), str(last), "do not fit")


def test_broken_yaml_in_config_yaml_is_one_line(runs, tmp_path, capsys) -> None:
    run = copy_run(runs["tce0"], tmp_path)
    (run / "config.yaml").write_text("name: bandit\nenv: {id: bandit\n")
    one_error_line(capsys, eval_args(run, out=tmp_path / "eval"), str(run / "config.yaml"), "not valid YAML")


def test_an_il_run_is_one_line_pointing_to_eval_il(tmp_path, capsys) -> None:
    from mpil.builders import digits, mnist
    from mpil.il.config import load_il_config
    from mpil.il.train import train

    mnist.build_mnist(tmp_path / "digits", digits.MnistConfig(per_digit=6, seed=3), workers=1, progress=False)
    cfg = load_il_config("configs/il/one_digit.yaml", [f"data.path={tmp_path / 'digits'}", "train.epochs=1",
                                                       "train.batch_size=16", "train.progress=false"])
    run = train(cfg, tmp_path / "il")
    one_error_line(capsys, eval_args(run, out=tmp_path / "eval"), str(run), "imitation-learning run",
                   "mpil eval il")


def test_a_truncated_metrics_file_is_one_line_naming_it(runs, tmp_path, capsys) -> None:
    run = copy_run(runs["tce0"], tmp_path)
    metrics = run / "metrics.jsonl"
    metrics.write_text(metrics.read_text()[:-40])
    one_error_line(capsys, eval_args(run, out=tmp_path / "eval"), str(metrics))


# -- item 13: a run from --init is self-contained --------------------------------------------------------------------
def il_checkpoint(run: Path, hidden: int) -> None:
    """An IL policy file (what `mpil train-il` saves as RUN/policy.pt) of an episodic ProDMP model that fits the
    bandit (its one-value context and the time stamp of a training segment)."""
    cfg = ModelConfig(encoder="vector", mp=bandit_config().mp, latent_dim=hidden, encoder_hidden=[hidden],
                      mean_hidden=[hidden], chol_hidden=[hidden], dropout=0.0)
    processor = ObservationProcessor("vectors", ["context"], time_features=["stamp"])
    policy = TrajectoryPolicy(build_model(cfg, (2,)), cfg, (2,), processor,
                              ActionSpace("joint", dt=0.02, horizon_steps=50), task=None, data_path="",
                              data_fingerprint=None, epoch=1, config={})
    policy.save(run / POLICY_FILE)


def test_a_run_from_init_evaluates_and_resumes_without_its_il_run(tmp_path, interrupted) -> None:
    il = tmp_path / "il"
    il_checkpoint(il, hidden=8)
    cfg = bandit_config("train.iterations=3")
    straight = trainer("tce")(cfg, tmp_path / "straight", init=il)
    with pytest.raises(KeyboardInterrupt):  # collects: eval 0, it 1, eval 1, it 2 <- killed there
        trainer("tce")(cfg, tmp_path / "resumed", init=il, collector=interrupted(cfg.mp, stop=4))
    assert load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")["iteration"] == 1
    shutil.rmtree(il)
    il_checkpoint(il, hidden=12)  # the IL run retrained with another architecture
    resumed = trainer("tce")(cfg, tmp_path / "resumed", init=il)
    drop = ("time_s", "sample_time_s", "update_time_s")
    strip = lambda rows: [{k: v for k, v in r.items() if k not in drop} for r in rows]  # noqa: E731
    assert strip(read_metrics(resumed)) == strip(read_metrics(straight))
    a = load_checkpoint(straight / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(resumed / "checkpoints" / "last.pt")["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    shutil.rmtree(il)  # and gone
    first = evaluate_runs([straight], tmp_path / "eval_straight", episodes=4)["final"]
    assert evaluate_runs([resumed], tmp_path / "eval_resumed", episodes=4)["final"] == first
