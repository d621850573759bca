"""Run folders shared by the IL and RL trainers: config, commit, metrics, TensorBoard, checkpoints, resume.

A run folder holds
    config.yaml      the resolved config            git.txt         the source commit
    metrics.jsonl    one row per epoch/iteration    metrics.csv     the same rows as CSV
    tb/              TensorBoard scalars            checkpoints/    last.pt (every step, resumable), best.pt

The loops stay in their own files (`mpil.il.train`, `mpil.rl.*`); this module only keeps the books. A
checkpoint is a dict; the trainers put in it what an exact resume needs (model, optimiser, generator states,
history) plus `model_config` and `obs_shape`, from which `load_model` rebuilds the network without the loop.
"""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
import yaml

from mpil.config import convert, read_yaml
from mpil.io import is_temporary, write_atomic
from mpil.models.config import ModelConfig, build_model
from mpil.models.models import TrajectoryModel

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter


class DivergedError(ValueError):
    """A loss went non-finite or exploded; the run stopped and its last good checkpoint is kept. A ValueError,
    since its cause is a setting (learning rate, data), so the CLI reports it as one line."""


def git_commit() -> str:
    """The commit of the source tree this module runs from ("unknown" outside a git checkout)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_checkpoint(path: Path, payload: Mapping[str, Any]) -> None:
    """torch.save `payload` to `path` atomically (a killed run never leaves a truncated checkpoint)."""
    buffer = io.BytesIO()
    torch.save(dict(payload), buffer)
    write_atomic(path, lambda f: f.write(buffer.getvalue()))


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint written by `save_checkpoint`; ValueError naming the file if it is missing or unreadable."""
    if not path.exists():
        raise ValueError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # truncated or foreign files raise anything from EOFError to pickle errors
        raise ValueError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(payload, dict) or "model" not in payload:
        raise ValueError(f"{path}: not an mpil checkpoint (no model weights)")
    return payload


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def config_differences(old: Mapping[str, Any], new: Mapping[str, Any], *, ignore: Iterable[str] = (),
                       may_grow: Iterable[str] = ()) -> list[str]:
    """Dotted keys whose values differ between two resolved configs, except the keys in `ignore`
    (bookkeeping that does not change the result) and the keys in `may_grow` when the new value is larger
    (more epochs or iterations extend a run)."""
    a, b = _flatten(old), _flatten(new)
    ignore, may_grow = set(ignore), set(may_grow)
    diffs = []
    for key in sorted(set(a) | set(b)):
        if key in ignore or a.get(key) == b.get(key):
            continue
        if key in may_grow and isinstance(a.get(key), int) and isinstance(b.get(key), int) and b[key] > a[key]:
            continue
        diffs.append(key)
    return diffs


class RunFolder:
    """The books of one run in `path`: config and commit at start, a metrics row per step, checkpoints.

    Args:
        path: the run folder (created).
        config: the resolved config as a plain nested dict (written as config.yaml).
        ignore, may_grow: passed to `config_differences` when a run is resumed.
        fingerprints: identities of the inputs (e.g. {"data": the dataset checksum}); a resume on other
            inputs is refused.
    """

    def __init__(self, path: Path | str, config: Mapping[str, Any], *, ignore: Iterable[str] = (),
                 may_grow: Iterable[str] = (), fingerprints: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        self.config = dict(config)
        self.ignore, self.may_grow = tuple(ignore), tuple(may_grow)
        self.fingerprints = dict(fingerprints or {})
        self.last = self.path / "checkpoints" / "last.pt"
        self.best = self.path / "checkpoints" / "best.pt"
        self.history: list[dict[str, Any]] = []
        self._writer: SummaryWriter | None = None  # opened by `start`

    def resume_state(self) -> dict[str, Any] | None:
        """The last checkpoint when the folder holds a compatible run, else None (a fresh run).

        Raises ValueError naming the differing config fields or inputs for an incompatible one."""
        if not self.last.exists():
            self._check_fresh()
            return None
        old = self._recorded_config()
        if not old:
            raise ValueError(f"{self.path} holds checkpoints/{self.last.name} but no config.yaml: not a run this "
                             "command can resume; choose another --out or delete it")
        if set(old) != set(self.config):
            raise ValueError(f"{self.path} holds a run of another kind (its config.yaml has the sections "
                             f"{', '.join(sorted(old)) or 'none'}); choose another --out or delete it")
        diffs = config_differences(old, self.config, ignore=self.ignore, may_grow=self.may_grow)
        if diffs:
            shown = ", ".join(f"{k} ({_flatten(old or {}).get(k)!r} -> {_flatten(self.config).get(k)!r})"
                              for k in diffs[:5])
            raise ValueError(f"{self.path} holds a run of a different config: {shown}; choose another --out or "
                             "delete it")
        state = load_checkpoint(self.last)
        for name, value in self.fingerprints.items():
            old_value = state.get("fingerprints", {}).get(name)
            if old_value is not None and old_value != value:
                raise ValueError(f"{self.path} was trained on other {name} (fingerprint {old_value[:12]}..., now "
                                 f"{value[:12]}...); choose another --out or delete it")
        self.history = list(state.get("history", []))
        return state

    def _recorded_config(self) -> dict[str, Any]:
        """The config.yaml of the folder as a mapping ({} if there is none); ValueError naming a broken one."""
        path = self.path / "config.yaml"
        if not path.exists():
            return {}
        old = read_yaml(path)
        if not isinstance(old, dict):
            raise ValueError(f"{path}: not a run config (a YAML mapping)")
        return old

    def _check_fresh(self) -> None:
        """Refuse a folder without last.pt unless it is empty or holds only what `start` writes before the
        first checkpoint of this same config (a run stopped during its first epoch or iteration): anything
        else is a user's folder or a run whose results a fresh start would overwrite."""
        if not self.path.exists():
            return
        if not self.path.is_dir():
            raise ValueError(f"{self.path} is a file, not a run folder; choose another --out")
        # what a writer killed mid-write left (the folder is locked: no live writer is in it) is not the user's
        entries = {p.name for p in self.path.iterdir() if not is_temporary(p.name)}
        checkpoints = self.path / "checkpoints"
        if checkpoints.is_dir() and all(is_temporary(p.name) for p in checkpoints.iterdir()):
            entries.discard("checkpoints")
        results = sorted(entries & {"metrics.jsonl", "metrics.csv", "checkpoints"})
        if results:
            raise ValueError(f"{self.path} holds results of a run ({', '.join(results)}) but no "
                             f"checkpoints/{self.last.name} to resume from; choose another --out or delete it")
        others = sorted(entries - {"config.yaml", "git.txt", "tb"})
        if others:
            raise ValueError(f"{self.path} is not empty and is not a run folder (it holds {', '.join(others[:5])}); "
                             "choose another --out or delete it")
        old = self._recorded_config()
        if old and config_differences(old, self.config, ignore=self.ignore):
            raise ValueError(f"{self.path} holds the start of a run of a different config; choose another --out "
                             "or delete it")

    def start(self) -> None:
        """Write config.yaml and git.txt and open TensorBoard (after `resume_state` accepted the folder)."""
        from torch.utils.tensorboard import SummaryWriter

        text = yaml.safe_dump(self.config, sort_keys=False)
        write_atomic(self.path / "config.yaml", lambda f: f.write(text.encode()))
        write_atomic(self.path / "git.txt", lambda f: f.write((git_commit() + "\n").encode()))
        self._writer = SummaryWriter(str(self.path / "tb"), purge_step=len(self.history) + 1)

    def log(self, row: Mapping[str, Any], step: int) -> None:
        """Append a metrics row (TensorBoard scalars for its numbers); metrics files rewritten whole."""
        self.history.append(dict(row))
        if self._writer is not None:
            for key, value in row.items():
                if isinstance(value, (int, float)) and not isinstance(value, bool) and key != "epoch":
                    self._writer.add_scalar(key, value, step)
        write_metrics(self.path, self.history)

    def save(self, payload: Mapping[str, Any], *, best: bool) -> None:
        """Checkpoint `payload` (plus the history and fingerprints) as last.pt, and as best.pt if `best`."""
        full = {**payload, "history": self.history, "fingerprints": self.fingerprints}
        if best:
            save_checkpoint(self.best, full)
        save_checkpoint(self.last, full)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def read_metrics(run: Path | str) -> list[dict[str, Any]]:
    """The rows of a run's metrics.jsonl, one per epoch/iteration (what `write_metrics` wrote); ValueError
    naming the file (and the line) when it is missing, or a row is not a JSON object."""
    path = Path(run) / "metrics.jsonl"
    if not path.is_file():
        raise ValueError(f"{path}: no such file (is {run} a run folder?)")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}, line {number}: not a JSON row ({e.msg}); the file is damaged") from None
        if not isinstance(row, dict):
            raise ValueError(f"{path}, line {number}: not a metrics row (a JSON object)")
        rows.append(row)
    return rows


def write_metrics(run: Path, history: list[dict[str, Any]]) -> None:
    """metrics.jsonl and metrics.csv, rewritten whole from the checkpointed history (consistent on resume)."""
    write_atomic(run / "metrics.jsonl", lambda f: f.write("".join(json.dumps(r) + "\n" for r in history).encode()))
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(history[0]))
    writer.writeheader()
    writer.writerows(history)
    write_atomic(run / "metrics.csv", lambda f: f.write(text.getvalue().encode()))


class DivergenceGuard:
    """Stops a run whose monitored values (losses, errors) go non-finite or explode: IL epochs and RL
    iterations alike.

    A value explodes when it exceeds the best (smallest) value of the same name so far by more than `factor`
    times max(|best|, 1): training uphill by orders of magnitude, not noise. A likelihood loss alone can miss
    it (the predicted covariance grows with the error), so trainers also watch an error such as the RMSE.
    `check` raises `DivergedError` naming `where`.
    """

    def __init__(self, factor: float = 1e3) -> None:
        self.factor = float(factor)
        self.best: dict[str, float] = {}

    def check(self, name: str, value: float, where: str) -> None:
        if not math.isfinite(value):
            raise DivergedError(f"{where}: the {name} is {value}; stopped, the last good checkpoint is kept (lower "
                                "the learning rate or check the data)")
        best = self.best.get(name, math.inf)
        if math.isfinite(best) and value > best + self.factor * max(abs(best), 1.0):
            raise DivergedError(f"{where}: the {name} exploded to {value:.3g} (best so far {best:.3g}); stopped, "
                                "the last good checkpoint is kept (lower the learning rate)")
        self.best[name] = min(best, value)


def load_model(run: Path | str, which: str = "best") -> tuple[TrajectoryModel, dict[str, Any]]:
    """The model (eval mode) of a run's checkpoints/<which>.pt and the checkpoint itself.

    Works for any run whose checkpoint carries `model_config` and `obs_shape` at its top level: train-il runs,
    so a later stage can start from one without knowing its trainer. (An RL run started from an IL run keeps
    the IL model's description under `il_model` instead: its weights are the RL policy's.)"""
    run = Path(run)
    path = run / "checkpoints" / f"{which}.pt"
    if not path.exists():
        raise ValueError(f"{run}: no checkpoint {path.name} (is it a run folder?)")
    ckpt = load_checkpoint(path)
    if "model_config" not in ckpt or "obs_shape" not in ckpt:
        raise ValueError(f"{path}: the checkpoint does not say which model it holds (model_config, obs_shape)")
    cfg = convert(ModelConfig, ckpt["model_config"], "model")
    model = build_model(cfg, tuple(ckpt["obs_shape"]))
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as e:
        raise ValueError(f"{path}: the weights do not fit the model of its config ({str(e).splitlines()[0]})") \
            from None
    return model.eval(), ckpt
