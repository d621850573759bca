"""Small file helpers shared across the toolkit."""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path next to `path`; rename it onto `path` when the block succeeds.

    A failure or kill inside the block leaves nothing under the final name (the temporary file is removed
    on failure; a killed process leaves only a hidden `.<name>.*.tmp` file). The file gets the usual umask
    permissions.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: Path, write: Callable[[IO[bytes]], None]) -> Path:
    """Call `write` on a temporary file next to `path`, then rename it onto `path` (see `atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "xb") as f:
        write(f)
    return Path(path)


def write_json_atomic(path: Path, payload: Any) -> Path:
    """Write `payload` as indented JSON to `path` atomically (see `write_atomic`)."""
    return write_atomic(path, lambda f: f.write((json.dumps(payload, indent=2) + "\n").encode()))


def save_figure(fig: Any, path: Path | str, dpi: int = 110) -> Path:
    """Write a matplotlib figure to `path` as PNG atomically (tight bounding box), then close it."""
    import matplotlib.pyplot as plt

    try:
        return write_atomic(Path(path), lambda f: fig.savefig(f, format="png", dpi=dpi, bbox_inches="tight"))
    finally:
        plt.close(fig)


def package_version() -> str:
    """The installed mpil version ("unknown" when run from a source tree that was never installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mpil")
    except PackageNotFoundError:
        return "unknown"
