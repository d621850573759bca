"""Typed experiment configs: YAML -> nested dataclasses, validated, with `key.sub=value` overrides.

A config is a tree of dataclasses whose fields carry type hints (int, float, str, bool, Literal, lists, unions,
nested dataclasses); `load_config` checks every value against its hint and names the offending key. Each
dataclass validates its own ranges in `__post_init__`. IL (`mpil.il.config`) and RL (`mpil.rl`) configs use it.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

T = TypeVar("T")


def convert(tp: Any, value: Any, where: str) -> Any:
    """`value` checked against / converted to the annotated type `tp`; ValueError naming `where`."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ValueError(f"{where} must be a mapping, got {value!r}")
        hints = typing.get_type_hints(tp)
        names = {f.name for f in dataclasses.fields(tp)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
        return tp(**{k: convert(hints[k], v, f"{where}.{k}".lstrip(".")) for k, v in value.items()})
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ValueError(f"{where} must be one of {list(typing.get_args(tp))}, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise ValueError(f"{where} must be a list, got {value!r}")
        (item,) = typing.get_args(tp)
        return [convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(tp):
            try:
                return convert(option, value, where)
            except ValueError as e:
                errors.append(str(e))
        raise ValueError(errors[0])
    if tp is float and isinstance(value, (int, float, str)) and not isinstance(value, bool):
        try:  # YAML 1.1 reads "1e-3" (no dot) as a string
            return float(value)
        except ValueError:
            pass
    if tp is type(None) and value is None:
        return None
    if isinstance(tp, type) and isinstance(value, tp) and not (tp is int and isinstance(value, bool)):
        return value
    raise ValueError(f"{where} must be of type {getattr(tp, '__name__', tp)}, got {value!r}")


def _set(tree: dict, dotted: str, value: Any) -> None:
    *parents, leaf = dotted.split(".")
    for key in parents:
        tree = tree.setdefault(key, {})
        if not isinstance(tree, dict):
            raise ValueError(f"--set {dotted}: {key} is not a section")
    tree[leaf] = value


def load_config(schema: type[T], path: Path | str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> T:
    """Read a YAML config (or the defaults of `schema`, a dataclass) and apply overrides "key.sub=value"
    (values parsed as YAML); returns the validated `schema` instance."""
    tree: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: no such config file")
        tree = _parse_yaml(path.read_text(), str(path)) or {}
        if not isinstance(tree, dict):
            raise ValueError(f"{path}: the config must be a YAML mapping")
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {item!r}")
        _set(tree, key.strip(), _parse_yaml(raw, f"--set {item}"))
    return convert(schema, tree, "")


def _parse_yaml(text: str, where: str) -> Any:
    """YAML -> Python, with a syntax error (a tab indent, an unclosed bracket) as one ValueError naming `where`."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ValueError(f"{where}: not valid YAML{at}: {problem}") from None


def config_to_dict(cfg: Any) -> dict:
    """Plain nested dict of a config (what is saved as the run's resolved config.yaml)."""
    return dataclasses.asdict(cfg)
