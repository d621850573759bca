"""`mpil import robomimic`: a robomimic HDF5 file into the episode store (`importers.write_imported`).

robomimic's documented schema: the group ``data`` with the attributes ``env_args`` (JSON: env_name, env_type,
env_kwargs) and ``total``; per demo ``data/demo_<n>`` the attribute ``num_samples`` (its steps N), the arrays
``actions`` (N, A), ``rewards`` (N,), ``dones`` (N,), optionally ``states`` (N, S), and the groups ``obs/`` and
``next_obs/`` of named (N, ...) arrays; ``mask/<filter key>`` lists demo names (bytes).

mpil's store is that layout, so the arrays keep their names: ``obs/<key>``, ``next_obs/<key>`` (taken after
the step), ``actions`` (role action), ``rewards`` (reward), ``dones`` (done), ``states``; other (N, ...) arrays
of a demo, one group deep at most, too (e.g. ``action_dict/<key>``); uint8 (N, H, W, C) observations are camera
frames (role image; camera ``<key>`` without ``_image``). The role ``state`` goes to `state` (default
``states``, where the demos have it). The demos are numbered in the order of their own numbers; each keeps
its name (attribute ``source_demo``) and its other attributes. The filter keys `splits` (default: those of
train, valid, test in the file) become the splits; the other filter keys are kept in
``extra["robomimic"]["filter_keys"]`` as episode indices. fps is the `fps` argument or ``env_kwargs.control_freq``
(robosuite's control rate); the task string is ``env_args["env_name"]``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from tqdm import tqdm

from mpil.data.importers import UNIT, identifier, imported_info, write_imported
from mpil.data.schema import ArraySpec, Role

REQUIRED = ("actions", "rewards", "dones", "obs")  # what every demo of the documented schema has
_ROLES: dict[str, Role] = {"actions": "action", "rewards": "reward", "dones": "done"}
_AFTER_STEP = ("rewards", "dones")
_DEFAULT_SPLITS = ("train", "valid", "test")


def _demos(data: h5py.Group, path: Path) -> list[str]:
    """The demo groups of `data`, by their number."""
    numbered = [(int(m[1]), name) for name in data if (m := re.fullmatch(r"demo_(\d+)", name))]
    if not numbered:
        raise ValueError(f"{path}: group 'data' holds no demo_<n> groups")
    return [name for _, name in sorted(numbered)]


def _arrays(demo: h5py.Group) -> dict[str, h5py.Dataset]:
    """The arrays of a demo, one group deep at most (``actions``, ``obs/<key>``, ...), by their path."""
    found: dict[str, h5py.Dataset] = {}
    for name, node in demo.items():
        if isinstance(node, h5py.Dataset):
            found[name] = node
        else:
            found.update({f"{name}/{key}": leaf for key, leaf in node.items() if isinstance(leaf, h5py.Dataset)})
    return found


def _check_demo(demo: h5py.Group, where: str) -> int:
    """Refuse a demo that lacks what the schema requires (naming all that is missing); return its steps."""
    missing = [key for key in REQUIRED if key not in demo]
    if "obs" in demo and not len(demo["obs"]):
        missing.append("obs/<key> (an empty obs group)")
    if "num_samples" not in demo.attrs:
        missing.append("attribute num_samples")
    if missing:
        raise ValueError(f"{where}: missing {', '.join(missing)} (robomimic's schema: "
                         "data/demo_<n>/{actions, rewards, dones, obs/<key>}, attribute num_samples)")
    return int(demo.attrs["num_samples"])


def _spec(name: str, node: h5py.Dataset, state: str | None, path: Path) -> ArraySpec:
    group, _, key = name.rpartition("/")
    store_name = f"{identifier(group)}/{identifier(key)}" if group else identifier(key)
    shape = tuple(node.shape[1:])
    image = group in ("obs", "next_obs") and node.dtype == np.uint8 and len(shape) == 3 and shape[-1] in (1, 3, 4)
    role: Role | None = "state" if name == state else _ROLES.get(name)
    if image and group == "obs":  # next_obs frames stay plain arrays: a second camera of the same name otherwise
        role = "image"
    return ArraySpec(store_name, node.dtype.name, shape, "intensity" if image else UNIT,
                     f"robomimic array '{name}' of {path.name}", role=role,
                     camera=key.removesuffix("_image") if role == "image" else None,
                     after_step=group == "next_obs" or name in _AFTER_STEP)


def _splits(f: h5py.File, demos: Sequence[str], wanted: Sequence[str] | None,
            path: Path) -> tuple[dict[str, list[int]], dict[str, list[int]]]:
    """(splits, the other filter keys) as episode indices, from ``mask/<key>``."""
    index = {name: i for i, name in enumerate(demos)}
    masks: dict[str, list[int]] = {}
    for key, node in (f["mask"].items() if "mask" in f else ()):
        names = [bytes(n).decode() if isinstance(n, bytes | np.bytes_) else str(n) for n in node[()]]
        unknown = [n for n in names if n not in index]
        if unknown:
            raise ValueError(f"{path}: filter key mask/{key} names {unknown[0]!r}, not a demo of data/")
        masks[key] = sorted(index[n] for n in names)
    chosen = [k for k in _DEFAULT_SPLITS if k in masks] if wanted is None else list(wanted)
    absent = [k for k in chosen if k not in masks]
    if absent:
        raise ValueError(f"{path}: --splits {', '.join(absent)}: no such filter key (mask/ holds "
                         f"{', '.join(masks) or 'none'})")
    owner: dict[int, str] = {}
    for key in chosen:
        for i in masks[key]:
            if i in owner:
                raise ValueError(f"{path}: filter keys {owner[i]!r} and {key!r} share {demos[i]}; the splits must "
                                 "not overlap (choose them with --splits)")
            owner[i] = key
    return {k: masks[k] for k in chosen}, {k: v for k, v in masks.items() if k not in chosen}


def _env_args(data: h5py.Group, path: Path) -> dict[str, Any]:
    if "env_args" not in data.attrs:
        raise ValueError(f"{path}: missing attribute env_args of group 'data' (robomimic's schema)")
    try:
        env_args = json.loads(data.attrs["env_args"])
    except (TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: attribute env_args of group 'data' is not JSON ({exc})") from None
    if not isinstance(env_args, dict):
        raise ValueError(f"{path}: attribute env_args of group 'data' is not a JSON object")
    return env_args


def _attribute(value: Any) -> Any:
    """An HDF5 attribute as the store writes it back (bytes as text)."""
    return value.decode(errors="replace") if isinstance(value, bytes | np.bytes_) else value


def import_robomimic(source: Path | str, out: Path | str, *, state: str | None = None, fps: float | None = None,
                     splits: Sequence[str] | None = None, force: bool = False, progress: bool = True) -> Path:
    """Import the robomimic HDF5 file `source` into a new episode store at `out`; return its file.

    Args:
        state: the array with the role ``state`` (default ``states`` where the demos have it, else none).
        fps: the control rate in Hz (default: ``env_args["env_kwargs"]["control_freq"]``; refused if neither).
        splits: the filter keys that become the splits (default: those of train, valid, test in the file).
        force: replace a dataset already at `out` (refused otherwise).
    """
    path = Path(source)
    if not h5py.is_hdf5(path):
        raise ValueError(f"{path}: {'not an HDF5 file' if path.is_file() else 'no such file'}")
    with h5py.File(path, "r") as f:
        if "data" not in f:
            raise ValueError(f"{path}: missing group 'data' (robomimic's schema: data/demo_<n>/...)")
        data = f["data"]
        env_args = _env_args(data, path)
        demos = _demos(data, path)
        lengths = [_check_demo(data[name], f"{path}: data/{name}") for name in demos]
        first = _arrays(data[demos[0]])
        state = state if state is not None else "states" if "states" in first else None
        if state is not None and state not in first:
            raise ValueError(f"{path}: --state {state!r} is not an array of {demos[0]} (it has {', '.join(first)})")
        specs = {name: _spec(name, node, state, path) for name, node in first.items()}
        clash = next(((a, b) for a in specs for b in specs if a < b and specs[a].name == specs[b].name), None)
        if clash:
            raise ValueError(f"{path}: arrays {clash[0]!r} and {clash[1]!r} would both be stored as "
                             f"{specs[clash[0]].name!r}")
        for name, steps in zip(demos, lengths):
            arrays = _arrays(data[name])
            if set(arrays) != set(first):
                diff = sorted(set(first) ^ set(arrays))
                raise ValueError(f"{path}: data/{name} and data/{demos[0]} differ in arrays {', '.join(diff)}")
            for key, node in arrays.items():
                if node.shape[:1] != (steps,) or node.shape[1:] != specs[key].shape or node.dtype != first[key].dtype:
                    raise ValueError(f"{path}: data/{name}/{key} is {node.dtype}{list(node.shape)}, expected "
                                     f"{first[key].dtype}[{steps}, {', '.join(map(str, specs[key].shape))}] "
                                     f"(num_samples {steps})")
        rate = fps if fps is not None else (env_args.get("env_kwargs") or {}).get("control_freq")
        if not isinstance(rate, int | float) or rate <= 0:
            raise ValueError(f"{path}: no control rate in env_args (env_kwargs.control_freq); give it with --fps")
        chosen, others = _splits(f, demos, splits, path)
        task = str(env_args.get("env_name", path.stem))
        info = imported_info(
            "robomimic", params={"source": str(path), "state": state, "fps": fps, "splits": list(chosen)},
            arrays=list(specs.values()), splits=list(chosen), fps=float(rate),
            task=task.replace("{", "{{").replace("}", "}}"),  # a format string: the name is literal
            license="not recorded by robomimic files: see the source dataset's terms",
            attribution=f"imported by `mpil import robomimic` from {path}",
            extra={"robomimic": {"env_args": env_args, "total": int(data.attrs.get("total", sum(lengths))),
                                 "filter_keys": others,
                                 "arrays": {spec.name: name for name, spec in specs.items()}}})

        def episodes() -> Iterator[tuple[dict[str, np.ndarray], dict[str, Any]]]:
            for name in tqdm(demos, desc="robomimic import", unit="demo", disable=not progress):
                demo = data[name]
                attrs = {k: _attribute(v) for k, v in demo.attrs.items() if k != "num_samples"}
                yield ({specs[key].name: node[()] for key, node in _arrays(demo).items()},
                       {**attrs, "source_demo": name})

        return write_imported(out, info, episodes(), chosen, force=force)
