"""Configs and run folders refuse what would silently change a result or lose work (issue 27, items 6-8, 16):
repeated YAML keys, unknown override sections, damaged metrics files, folders that are not resumable runs;
and `base:` inheritance of config files."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import pytest

from mpil.config import config_to_dict, convert, load_config, read_config_tree
from mpil.il.config import load_il_config
from mpil.rl.config import load_rl_config
from mpil.runs import RunFolder, read_metrics

CONFIG = Path("configs/il/one_digit.yaml")


def test_a_repeated_section_is_an_error_naming_the_file_and_line(tmp_path) -> None:
    path = tmp_path / "twice.yaml"
    text = CONFIG.read_text()
    path.write_text(text + "train:\n  iterations: 1\n")
    line = len(text.splitlines()) + 1
    with pytest.raises(ValueError, match=rf"twice\.yaml: not valid YAML \(line {line}, .*duplicate key 'train'"):
        load_il_config(path)


def test_a_repeated_field_inside_a_section_is_an_error(tmp_path) -> None:
    path = tmp_path / "field.yaml"
    path.write_text("train:\n  lr: 0.001\n  lr: 0.1\n")
    with pytest.raises(ValueError, match=r"field\.yaml: not valid YAML \(line 3, .*duplicate key 'lr' \(first on "
                                         r"line 2\)"):
        load_il_config(path)


@pytest.mark.parametrize("override, needle", [
    ("nosection.x=1", "'nosection' is not a key of the top level"),
    ("train.nokey=1", "'nokey' is not a key of train"),
])
def test_an_unknown_override_key_names_the_set_and_its_section(override, needle) -> None:
    with pytest.raises(ValueError, match=f"--set {override}: {needle} \\(known: "):
        load_il_config(CONFIG, [override])
    with pytest.raises(ValueError, match=f"--set {override}: "):
        load_rl_config("configs/rl/bandit.yaml", [override])


def test_an_unknown_key_in_a_file_names_the_file(tmp_path) -> None:
    path = tmp_path / "typo.yaml"
    path.write_text("trian:\n  lr: 0.1\n")
    with pytest.raises(ValueError, match=r"typo\.yaml: unknown key\(s\) trian in the top level; known: "):
        load_il_config(path)


def test_a_damaged_metrics_file_names_the_file_and_line(tmp_path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text('{"epoch": 1, "loss": 0.5}\n{"epoch": 2, "lo')
    with pytest.raises(ValueError, match=r"metrics\.jsonl, line 2: not a JSON row"):
        read_metrics(run)
    with pytest.raises(ValueError, match=r"metrics\.jsonl: no such file"):
        read_metrics(tmp_path / "nothing")


def _finished_run(path: Path, rows: int) -> RunFolder:
    run = RunFolder(path, {"name": "x", "train": {"epochs": rows}})
    assert run.resume_state() is None
    run.start()
    for epoch in range(1, rows + 1):
        run.log({"epoch": epoch, "loss": 1.0 / epoch}, epoch)
        run.save({"model": {}, "epoch": epoch}, best=True)
    run.close()
    return run


def test_a_run_without_last_checkpoint_is_refused_not_overwritten(tmp_path) -> None:
    run = _finished_run(tmp_path / "run", rows=30)
    run.last.unlink()  # best.pt and the metrics stay
    before = (run.path / "metrics.jsonl").read_text()
    again = RunFolder(run.path, {"name": "x", "train": {"epochs": 30}})
    with pytest.raises(ValueError, match=r"holds results of a run \(checkpoints, metrics.csv, metrics.jsonl\) but "
                                         r"no checkpoints/last.pt"):
        again.resume_state()
    assert (run.path / "metrics.jsonl").read_text() == before


def test_a_folder_that_is_not_a_run_is_refused_and_left_alone(tmp_path) -> None:
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("my notes")
    (folder / "config.yaml").write_text("mine: true\n")
    with pytest.raises(ValueError, match=r"mine is not empty and is not a run folder \(it holds notes.txt\)"):
        RunFolder(folder, {"name": "x"}).resume_state()
    assert (folder / "config.yaml").read_text() == "mine: true\n"


def test_a_run_stopped_before_its_first_checkpoint_starts_afresh(tmp_path) -> None:
    config = {"name": "x", "train": {"epochs": 3}}
    first = RunFolder(tmp_path / "run", config)
    assert first.resume_state() is None
    first.start()  # killed during epoch 1: config.yaml, git.txt and tb/ only
    first.close()
    assert RunFolder(tmp_path / "run", config).resume_state() is None
    with pytest.raises(ValueError, match="the start of a run of a different config"):
        RunFolder(tmp_path / "run", {"name": "x", "train": {"epochs": 4, "lr": 1}}).resume_state()


def test_a_run_of_another_kind_is_refused(tmp_path) -> None:
    run = _finished_run(tmp_path / "run", rows=2)
    with pytest.raises(ValueError, match="holds a run of another kind"):
        RunFolder(run.path, {"algo": "tce", "train": {"epochs": 2}}).resume_state()


def test_train_il_refuses_an_out_folder_holding_the_users_files(tmp_path, capsys) -> None:
    """Item 8 end to end: the user's config.yaml and metrics files survive a train-il pointed at them."""
    from cli.main import main
    from mpil.builders.digits import MnistConfig
    from mpil.builders.mnist import build_mnist

    data = build_mnist(tmp_path / "digits", MnistConfig(per_digit=12, seed=3), workers=1, progress=False)
    folder = tmp_path / "results"
    folder.mkdir()
    files = {"config.yaml": "mine: 1\n", "metrics.csv": "a,b\n1,2\n", "metrics.jsonl": '{"a": 1}\n'}
    for name, text in files.items():
        (folder / name).write_text(text)
    assert main(["train-il", "--config", str(CONFIG), "--out", str(folder), "--set", f"data.path={data}"]) == 1
    assert "choose another --out or delete it" in capsys.readouterr().err
    assert {p.name: p.read_text() for p in folder.iterdir()} == files


# -- base: inheritance ----------------------------------------------------------------------------------------
def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_config_inherits_its_bases_depth_first(tmp_path) -> None:
    _write(tmp_path, "root.yaml", "name: root\ntrain: {lr: 0.1, epochs: 5, batch_size: 8}\n")
    _write(tmp_path, "sub/mid.yaml", "base: ../root.yaml\ntrain: {epochs: 7}\nmodel: {encoder: vector}\n")
    _write(tmp_path, "other.yaml", "train: {batch_size: 16}\n")
    leaf = _write(tmp_path, "sub/leaf.yaml", "base: [mid.yaml, ../other.yaml]\ntrain: {lr: 0.01}\n")
    tree = read_config_tree(leaf)
    assert tree["train"] == {"lr": 0.01, "epochs": 7, "batch_size": 16}
    assert tree["model"] == {"encoder": "vector"}
    assert "name" not in tree  # never inherited
    cfg = load_il_config(leaf)
    assert cfg.name == "leaf" and cfg.train.epochs == 7 and cfg.model.encoder == "vector"


def test_an_inherited_config_resolves_to_the_same_config_as_its_copy(tmp_path) -> None:
    base = _write(tmp_path, "base.yaml", CONFIG.read_text())
    variant = _write(tmp_path, "variant.yaml", f"base: {base.name}\nname: one_digit_prodmp\n")
    assert config_to_dict(load_il_config(variant)) == config_to_dict(load_il_config(CONFIG))


@pytest.mark.parametrize("files, error", [
    ({"a.yaml": "base: b.yaml\n", "b.yaml": "base: a.yaml\n"}, r"b\.yaml: base a\.yaml makes a cycle \(.*a\.yaml -> "),
    ({"a.yaml": "base: a.yaml\n"}, r"a\.yaml: base a\.yaml makes a cycle"),
    ({"a.yaml": "base: missing.yaml\n"}, r"missing\.yaml: no such config file \(named as base by .*a\.yaml\)"),
    ({"a.yaml": "base: 3\n"}, r"a\.yaml: base must be a file name or a list of file names"),
    ({"a.yaml": "base: b.yaml\n", "b.yaml": "- 1\n"}, r"b\.yaml: the config must be a YAML mapping"),
    ({"a.yaml": "base: b.yaml\n", "b.yaml": "nope: 1\n"}, r"a\.yaml: unknown key\(s\) nope"),
])
def test_bad_bases_are_one_error_naming_the_files(tmp_path, files, error) -> None:
    for name, text in files.items():
        _write(tmp_path, name, text)
    with pytest.raises(ValueError, match=error):
        load_il_config(tmp_path / "a.yaml")


def test_every_shipped_config_still_resolves(tmp_path) -> None:
    """The loader change keeps every shipped config loadable (their names are explicit)."""
    for path in sorted(Path("configs/il").glob("*.yaml")):
        assert load_il_config(path).name
    for path in sorted(Path("configs/rl").glob("*.yaml")):
        assert load_rl_config(path).name
    shutil.rmtree(tmp_path, ignore_errors=True)


# -- mpil config show -------------------------------------------------------------------------------------------
def test_config_show_prints_what_a_run_records(tmp_path, capsys) -> None:
    """The resolved config printed equals the config.yaml a finetune run writes (less the run's own init
    entry), and the printed YAML of an IL variant equals its loaded config."""
    import yaml

    from cli.main import main

    assert main(["config", "show", "configs/rl/bandit.yaml", "--set", "train.iterations=2"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert main(["finetune", "--algo", "tce", "--config", "configs/rl/bandit.yaml", "--out", str(tmp_path / "rl"),
                 "--set", "train.iterations=2"]) == 0
    capsys.readouterr()
    recorded = yaml.safe_load((tmp_path / "rl" / "config.yaml").read_text())
    assert {k: v for k, v in recorded.items() if k != "init"} == shown

    assert main(["config", "show", "configs/il/box_push_cnmp.yaml"]) == 0
    assert yaml.safe_load(capsys.readouterr().out) == config_to_dict(load_il_config("configs/il/box_push_cnmp.yaml"))


def test_config_show_refuses_a_file_of_neither_kind(tmp_path, capsys) -> None:
    from cli.main import main

    path = _write(tmp_path, "odd.yaml", "train: {lr: 0.1}\n")
    assert main(["config", "show", str(path)]) == 1
    assert "cannot tell an IL config" in capsys.readouterr().err


@dataclass
class _Train:
    RENAMED: ClassVar[dict[str, str]] = {"lr_final_factor": "final_lr_fraction"}
    final_lr_fraction: float = 0.01


@dataclass
class _Root:
    train: _Train = field(default_factory=_Train)


def test_a_renamed_key_is_refused_with_its_new_name() -> None:
    with pytest.raises(ValueError, match="^--set train.lr_final_factor=0.1: train.lr_final_factor is now called "
                                         "train.final_lr_fraction$"):
        load_config(_Root, None, ["train.lr_final_factor=0.1"])
    with pytest.raises(ValueError, match="^train.lr_final_factor is now called train.final_lr_fraction$"):
        convert(_Root, {"train": {"lr_final_factor": 0.1}}, "")


def test_a_bad_override_value_names_the_set_not_the_file(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"^--set train.seed=-1: train.seed must be in \[0, 2\*\*32\), got -1$"):
        load_rl_config("configs/rl/bandit.yaml", ["train.seed=-1"])
    path = _write(tmp_path, "bad.yaml", "train: {seed: -1}\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: train.seed must be"):
        load_rl_config(path, ["train.iterations=2"])


@pytest.mark.parametrize("override, needle", [("model.noise_var=-1.0", "model.noise_var must be a finite variance"),
                                              ("model.noise_var=.nan", "model.noise_var must be a finite variance"),
                                              ("model.min_std=0", "model.min_std must be a finite std > 0"),
                                              ("model.dropout=1.0", "model.dropout must be in")])
def test_model_regularisers_are_checked_where_they_are_set(override, needle) -> None:
    """A negative noise variance used to surface as "min_var" from inside the pairwise NLL (issue 27, item 18)."""
    with pytest.raises(ValueError, match=f"--set {override}: {needle}"):
        load_il_config(CONFIG, [override])


def test_a_run_killed_while_writing_its_first_files_starts_afresh(tmp_path) -> None:
    """A kill inside `start` or the first checkpoint leaves hidden temporaries of dead writers: not a user's
    files (a SIGKILLed sweep cell must resume)."""
    config = {"name": "x", "train": {"epochs": 3}}
    first = RunFolder(tmp_path / "run", config)
    assert first.resume_state() is None
    first.start()
    first.close()
    (tmp_path / "run" / ".git.txt.999999.2ded9274.tmp").write_text("half")
    (tmp_path / "run" / "checkpoints").mkdir()
    (tmp_path / "run" / "checkpoints" / ".last.pt.999999.0123abcd.tmp").write_bytes(b"half")
    assert RunFolder(tmp_path / "run", config).resume_state() is None
    (tmp_path / "run" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=r"not a run folder \(it holds notes.txt\)"):
        RunFolder(tmp_path / "run", config).resume_state()
