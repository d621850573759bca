"""`mpil eval il` refuses what it cannot evaluate faithfully (issue 27): another dataset than the run was
trained on, options that mean nothing for the run kind, ambiguous output folders, RL runs; and train-il refuses
a horizon longer than the demos."""

from __future__ import annotations

import json
import shutil

import matplotlib.image
import pytest

from cli.main import main
from mpil.builders import digits, mnist
from mpil.builders.robot_demos import build_robot_demos
from mpil.data import open_dataset
from mpil.il.config import load_il_config
from mpil.il.evaluate import evaluate_runs
from mpil.il.train import train


@pytest.fixture(scope="module")
def digit_run(tmp_path_factory):
    """A tiny digit set and a one-epoch run on it."""
    root = tmp_path_factory.mktemp("digits")
    mnist.build_mnist(root / "data", digits.MnistConfig(per_digit=6, seed=3), workers=1, progress=False)
    cfg = load_il_config("configs/il/one_digit.yaml", [f"data.path={root / 'data'}", "train.epochs=1",
                                                       "train.batch_size=16", "train.progress=false"])
    return train(cfg, root / "run")


@pytest.fixture(scope="module")
def push_set(tmp_path_factory):
    return build_robot_demos("box_push", tmp_path_factory.mktemp("push"), num_demos=10, seed=3, workers=1,
                             progress=False)


@pytest.fixture(scope="module")
def push_run(push_set, tmp_path_factory):
    """A one-epoch box-push ProDMP run, evaluated with one mean rollout."""
    cfg = load_il_config("configs/il/box_push.yaml", [
        f"data.path={push_set}", "train.progress=false", "train.batch_size=256", "train.epochs=1",
        "data.segment_stride=5", "closed_loop.rollouts=1", "closed_loop.modes=[mean]"])
    return train(cfg, tmp_path_factory.mktemp("push_run") / "run")


def _pointed_at(run, tmp_path, data):
    """A copy of `run` whose config's data.path is `data` (what a rebuilt data folder looks like to it)."""
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    config = copy / "config.yaml"
    old = load_il_config(config).data.path
    config.write_text(config.read_text().replace(f"path: {old}", f"path: {data}"))
    assert load_il_config(config).data.path == str(data)
    return copy


def _error_line(capsys, argv: list[str]) -> str:
    """The one error line `mpil ARGV` prints (exit status 1)."""
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mpil: error: "), err
    return err


# -- 1: the dataset must be the one the checkpoint was trained on ---------------------------------------------
def test_eval_of_a_digit_run_on_a_rebuilt_dataset_is_refused(digit_run, tmp_path, capsys):
    other = tmp_path / "data"
    mnist.build_mnist(other, digits.MnistConfig(per_digit=6, seed=4), workers=1, progress=False)
    run = _pointed_at(digit_run, tmp_path, other)
    err = _error_line(capsys, ["eval", "il", str(run)])
    assert f"{other}" in err and f"{run}" in err and "not the dataset" in err
    assert not (run / "eval").exists()


def test_eval_of_a_robot_run_on_a_rebuilt_dataset_is_refused(push_run, tmp_path, capsys):
    other = build_robot_demos("box_push", tmp_path / "data", num_demos=10, seed=4, workers=1, progress=False)
    run = _pointed_at(push_run, tmp_path, other)
    err = _error_line(capsys, ["eval", "il", str(run), "--rollouts", "1", "--workers", "1", "--quiet"])
    assert f"{other}" in err and f"{run}" in err and "not the dataset" in err
    assert not (run / "eval").exists()


# -- 5: options of the other run kind -------------------------------------------------------------------------
@pytest.mark.parametrize(("option", "needle"), [(["--samples", "5"], "--samples"),
                                                (["--replan", "0,0.5"], "--replan"),
                                                (["--split", "nosuch"], "no split 'nosuch'")])
def test_robot_eval_refuses_options_it_cannot_honour(push_run, capsys, option, needle):
    err = _error_line(capsys, ["eval", "il", str(push_run), "--rollouts", "1", "--quiet", *option])
    assert needle in err and str(push_run) in err


def test_robot_eval_takes_its_starts_from_the_given_split(push_set, push_run, tmp_path):
    with open_dataset(push_set) as ds:
        train_seeds = {int(ds.episode(int(i), [])[1]["seed"]) for i in ds.split("train")}
    (metrics,) = evaluate_runs([push_run], tmp_path / "eval", workers=1, progress=False, split="train")
    assert metrics["split"] == "train" and metrics["starts"] == {"train": 1, "fresh": 0}
    rollout = json.loads((tmp_path / "eval" / "rollouts.jsonl").read_text().splitlines()[0])
    assert rollout["source"] == "train" and rollout["seed"] in train_seeds


def test_digit_eval_refuses_robot_options(digit_run, capsys):
    err = _error_line(capsys, ["eval", "il", str(digit_run), "--rollouts", "3"])
    assert "--rollouts" in err and str(digit_run) in err


# -- 9: several runs of one folder name -----------------------------------------------------------------------
def test_runs_of_one_folder_name_get_their_own_output_and_panel(push_run, tmp_path, capsys):
    a, b = tmp_path / "a" / "run", tmp_path / "b" / "run"
    shutil.copytree(push_run, a)
    shutil.copytree(push_run, b)
    out = tmp_path / "out"
    assert main(["eval", "il", str(a), str(b), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    runs = {json.loads((out / name / "closed_loop.json").read_text())["run"] for name in ("a_run", "b_run")}
    assert runs == {str(a), str(b)}
    height, width, _ = matplotlib.image.imread(out / "commands.png").shape
    assert width > 2 * height  # two panels side by side, not one per config name


def test_a_run_named_twice_is_refused(digit_run, tmp_path):
    with pytest.raises(ValueError, match="named twice"):
        evaluate_runs([digit_run, f"{digit_run}/"], tmp_path / "out")


# -- 16: errors that name what is wrong -----------------------------------------------------------------------
def test_eval_il_on_an_rl_run_points_to_eval_rl(tmp_path, capsys):
    from mpil.rl import trainer
    from mpil.rl.config import load_rl_config

    cfg = load_rl_config("configs/rl/bandit_bbrl.yaml", ["train.iterations=1", "train.progress=false"])
    run = trainer("bbrl")(cfg, tmp_path / "rl")
    err = _error_line(capsys, ["eval", "il", str(run)])
    assert "RL run" in err and "mpil eval rl" in err and str(run) in err


@pytest.mark.parametrize(("overrides", "needles"), [
    (["data.horizon_steps=1000"], ("data.horizon_steps (1000)", "150 steps")),
    (["data.horizon_steps=50"], ("data.horizon_steps (50", "model.mp.tau (0.5 s)")),
])
def test_a_horizon_beyond_the_episodes_or_the_primitive_is_refused_before_training(push_set, tmp_path, overrides,
                                                                                   needles):
    cfg = load_il_config("configs/il/box_push.yaml", [f"data.path={push_set}", "train.progress=false",
                                                      "train.epochs=1", "data.segment_stride=5", *overrides])
    with pytest.raises(ValueError) as info:
        train(cfg, tmp_path / "run")
    for needle in needles:
        assert needle in str(info.value), str(info.value)
    assert not (tmp_path / "run" / "config.yaml").exists()
