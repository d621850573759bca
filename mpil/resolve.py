"""Which schema a config file uses, IL or RL, and the config fully resolved: what `mpil config show` prints
and what a run would record as its config.yaml (bases merged, defaults filled in, overrides applied)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

from mpil.config import config_to_dict, read_config_tree
from mpil.il.config import ILConfig, load_il_config
from mpil.rl.config import RLConfig, load_rl_config

ConfigKind = Literal["il", "rl"]


def _sections(schema: type) -> set[str]:
    return {f.name for f in dataclasses.fields(schema)}


def config_kind(path: Path | str) -> ConfigKind:
    """"il" or "rl", from the sections only one of the two schemas has (e.g. `data` or `env`); ValueError
    naming the file when its sections fit neither or both."""
    tree = read_config_tree(path)
    il_only, rl_only = _sections(ILConfig) - _sections(RLConfig), _sections(RLConfig) - _sections(ILConfig)
    il, rl = bool(set(tree) & il_only), bool(set(tree) & rl_only)
    if il == rl:
        raise ValueError(f"{path}: cannot tell an IL config (sections {', '.join(sorted(il_only))}) from an RL "
                         f"config (sections {', '.join(sorted(rl_only))}) by its sections {', '.join(sorted(tree))}")
    return "il" if il else "rl"


def resolve_config(path: Path | str, overrides: list[str] | tuple[str, ...] = ()) -> tuple[ConfigKind, dict[str, Any]]:
    """The kind of the config file `path` and its resolved, validated config as a plain nested dict."""
    kind = config_kind(path)
    cfg = (load_il_config if kind == "il" else load_rl_config)(path, overrides)
    return kind, config_to_dict(cfg)
