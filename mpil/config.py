"""Typed experiment configs: YAML -> nested dataclasses, validated, with `key.sub=value` overrides.

A config is a tree of dataclasses whose fields carry type hints (int, float, str, bool, Literal, lists, unions,
nested dataclasses); `load_config` checks every value against its hint and names the offending key. Each
dataclass validates its own ranges in `__post_init__`. IL (`mpil.il.config`) and RL (`mpil.rl`) configs use it.

A file may inherit with `base: other.yaml` (or a list), so a variant states only its difference:

    base: box_push.yaml
    model: {kind: cnmp}
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import yaml

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


def convert(tp: Any, value: Any, where: str) -> Any:
    """`value` checked against / converted to the annotated type `tp`; ValueError naming `where`.

    A dataclass may list keys it no longer has as `RENAMED: ClassVar[dict[str, str]]` (old -> new field
    name): an old key is refused with the new name, so a config written for an earlier release gets a hint."""
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ValueError(f"{where} must be a mapping, got {value!r}")
        hints = typing.get_type_hints(tp)
        names = {f.name for f in dataclasses.fields(tp)}
        unknown = sorted(set(value) - names)
        renames: dict[str, str] = getattr(tp, "RENAMED", {})
        renamed = [k for k in unknown if k in renames]
        if renamed:
            prefix = f"{where}." if where else ""
            raise ValueError("; ".join(f"{prefix}{k} is now called {prefix}{renames[k]}" for k in renamed))
        if unknown:
            raise ValueError(f"unknown key(s) {', '.join(unknown)} in {where or 'the top level'}; known: "
                             f"{', '.join(sorted(names))}")
        defaults = _section_defaults(tp)
        return tp(**{k: convert(hints[k], _merge(defaults[k], v) if k in defaults and isinstance(v, dict) else v,
                                f"{where}.{k}".lstrip(".")) for k, v in value.items()})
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


def _section_defaults(tp: type) -> dict[str, dict]:
    """The default of each section (a dataclass field holding a dataclass) of `tp` as a plain tree: a config's
    section changes its field's default key by key, so a schema may give a section other defaults than its class
    (the RL config's `mp` is the box-pushing ProDMP, the IL config's the class defaults)."""
    out = {}
    for f in dataclasses.fields(tp):
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
            if dataclasses.is_dataclass(default) and not isinstance(default, type):
                out[f.name] = config_to_dict(default)
    return out


def _set(tree: dict, dotted: str, value: Any) -> None:
    *parents, leaf = dotted.split(".")
    for key in parents:
        tree = tree.setdefault(key, {})
        if not isinstance(tree, dict):
            raise ValueError(f"--set {dotted}: {key} is not a section")
    tree[leaf] = value


def _check_key(schema: type, dotted: str, item: str) -> None:
    """ValueError naming the override `item` when `dotted` is not a key of `schema` (checked as deep as the
    schema's nested dataclasses go), so a typo names the `--set` and its section, not an empty path."""
    tp: Any = schema
    where: list[str] = []
    for key in dotted.split("."):
        if not dataclasses.is_dataclass(tp):
            return  # below a non-dataclass field (a union, a mapping): `convert` checks the value
        hints = typing.get_type_hints(tp)
        renames: dict[str, str] = getattr(tp, "RENAMED", {})
        if key in renames:
            raise ValueError(f"--set {item}: {'.'.join([*where, key])} is now called "
                             f"{'.'.join([*where, renames[key]])}")
        if key not in {f.name for f in dataclasses.fields(tp)}:  # hints also hold ClassVars (RENAMED)
            section = ".".join(where) or "the top level"
            known = ", ".join(sorted(f.name for f in dataclasses.fields(tp)))
            raise ValueError(f"--set {item}: {key!r} is not a key of {section} (known: {known})")
        tp, where = hints[key], [*where, key]


def _merge(base: dict, child: dict) -> dict:
    """`child` over `base`: mappings merge key by key, anything else (lists included) is replaced."""
    merged = dict(base)
    for key, value in child.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def read_config_tree(path: Path | str, _chain: tuple[Path, ...] = ()) -> dict:
    """The plain tree of a YAML config file with its `base:` files resolved.

    `base:` names one file or a list of files, relative to the file that names them. Bases are resolved
    depth-first and merged in order, then the file's own keys go on top (mappings merge key by key, other
    values replace). `name` is never inherited (two configs would share a run folder). A missing base, a
    cycle, or a file that is not a mapping is one ValueError naming the files.
    """
    path = Path(path)
    chain = (*_chain, path.resolve())
    if not path.is_file():
        via = f" (named as base by {_chain[-1]})" if _chain else ""
        raise ValueError(f"{path}: no such config file{via}")
    tree = read_yaml(path)
    if tree is None:
        tree = {}
    if not isinstance(tree, dict):
        raise ValueError(f"{path}: the config must be a YAML mapping")
    bases = tree.pop("base", [])
    if isinstance(bases, str):
        bases = [bases]
    if not isinstance(bases, list) or not all(isinstance(b, str) and b for b in bases):
        raise ValueError(f"{path}: base must be a file name or a list of file names, got {bases!r}")
    merged: dict = {}
    for name in bases:
        base = path.parent / name
        if base.resolve() in chain:
            cycle = " -> ".join(str(p) for p in (*chain, base.resolve()))
            raise ValueError(f"{path}: base {name} makes a cycle ({cycle})")
        inherited = read_config_tree(base, chain)
        inherited.pop("name", None)
        merged = _merge(merged, inherited)
    return _merge(merged, tree)


def load_config(schema: type[T], path: Path | str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> T:
    """Read a YAML config (or the defaults of `schema`, a dataclass) and apply overrides "key.sub=value"
    (values parsed as YAML); returns the validated `schema` instance.

    The file's `base:` files are resolved first (`read_config_tree`); a file's `name` defaults to its stem
    when `schema` has a `name` field. Errors name the file, or the `--set` for an unknown override key."""
    tree: dict = {}
    if path is not None:
        tree = read_config_tree(path)
        if "name" in {f.name for f in dataclasses.fields(schema)}:
            tree.setdefault("name", Path(path).stem)
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {item!r}")
        _check_key(schema, key, item)
        _set(tree, key, _parse_yaml(raw, f"--set {item}"))
    try:
        return convert(schema, tree, "")
    except ValueError as e:
        # name where the offending value came from: the override of the key the message starts with, else the file
        message = str(e)
        culprit = next((item for item in overrides if message.startswith(item.partition("=")[0].strip() + " ")),
                       None)
        if culprit is not None:
            raise ValueError(f"--set {culprit}: {message}") from None
        if path is None:
            raise
        raise ValueError(f"{path}: {message}") from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, except that a key repeated in one mapping is an error: by default the second
    silently replaces the first, and a repeated section would drop every field it does not repeat."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: SafeLoader's own error follows
                continue
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first on line {first + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def read_yaml(path: Path | str) -> Any:
    """The YAML document in `path`; one ValueError naming the file (and the line) for a syntax error or a
    repeated key, or an unreadable file."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read it ({e})") from None
    return _parse_yaml(text, str(path))


def _parse_yaml(text: str, where: str) -> Any:
    """YAML -> Python, with a syntax error (a tab indent, an unclosed bracket, a repeated key) as one
    ValueError naming `where`."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ValueError(f"{where}: not valid YAML{at}: {problem}") from None


def config_to_dict(cfg: Any) -> dict:
    """Plain nested dict of a config (what is saved as the run's resolved config.yaml)."""
    return dataclasses.asdict(cfg)
