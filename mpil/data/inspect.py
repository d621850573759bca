"""`mpil dataset info` and `mpil dataset preview`: a summary of a dataset and a picture of its items."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mpil.data.store import StoredDataset, describe_leftovers, leftovers, open_dataset
from mpil.io import save_figure


def summarize(path: Path | str, *, verify: bool = True) -> dict[str, Any]:
    """A JSON-ready summary: metadata, item and split counts, arrays, file size, checksum status, and the
    temporaries killed builds left beside the file (`leftovers`)."""
    with open_dataset(path, verify=verify) as ds:  # raises DatasetError on a mismatch
        info = ds.info
        return {
            "path": str(ds.path),
            "builder": info.builder, "builder_version": info.builder_version, "layout": info.layout,
            "items": len(ds), "frames": _frames(ds),
            "splits": {name: int(len(ds.split(name))) for name in info.splits},
            "fps": info.fps, "task": info.task, "seed": info.seed, "created": info.created,
            "license": info.license, "attribution": info.attribution, "schema_version": info.schema_version,
            "file_bytes": ds.path.stat().st_size, "sha256": ds.checksum, "checksum": "ok" if verify else "not checked",
            "leftovers": [str(p) for p in leftovers(ds.path)],
            "arrays": [{"name": s.name, "dtype": s.dtype, "shape": list(s.shape), "unit": s.unit,
                        "shared": s.shared, "description": s.description} for s in info.arrays],
            "params": info.params, "extra": info.extra,
        }


def _frames(ds: StoredDataset) -> int:
    if ds.info.layout == "episodes":
        return int(ds.file["data"].attrs.get("total", 0))
    per_step = [s for s in ds.info.arrays if s.per_step]
    return len(ds) * per_step[0].shape[0] if per_step else len(ds)


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as the aligned text `mpil dataset info` prints."""
    size = summary["file_bytes"] / 2**20
    lines = [
        f"{summary['path']}",
        f"  builder   {summary['builder']} v{summary['builder_version']} ({summary['layout']}), "
        f"seed {summary['seed']}, created {summary['created']}",
        f"  items     {summary['items']} ({summary['frames']} frames at {summary['fps']:g} Hz); "
        + ", ".join(f"{k} {v}" for k, v in summary["splits"].items()),
        f"  task      {summary['task']!r}",
        f"  file      {size:.1f} MiB, sha256 {summary['sha256'][:16]}... ({summary['checksum']})",
        f"  license   {summary['license']}",
    ]
    if summary["leftovers"]:
        lines.append(f"  leftovers {describe_leftovers([Path(p) for p in summary['leftovers']])}")
    lines.append("  arrays")
    width = max(len(a["name"]) for a in summary["arrays"])
    for a in summary["arrays"]:
        shape = ("" if a["shared"] else "N x ") + ("x".join(map(str, a["shape"])) or "scalar")
        lines.append(f"    {a['name']:<{width}}  {a['dtype']:<8} {shape:<14} [{a['unit']}]  {a['description']}")
    return "\n".join(lines)


def preview(path: Path | str, out: Path | str, *, count: int = 30, seed: int = 0) -> Path:
    """Draw a grid of items to the PNG `out`: digit images with their trajectories, or episode plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    with open_dataset(path) as ds:
        if ds.info.layout == "samples":
            fig = _sample_grid(ds, count, seed, plt)
        else:
            fig = _episode_plots(ds, count, seed, plt)
    return save_figure(fig, out)


def _pick(n: int, count: int, seed: int) -> np.ndarray:
    return np.sort(np.random.default_rng(seed).choice(n, size=min(n, count), replace=False))


def _sample_grid(ds: StoredDataset, count: int, seed: int, plt: Any) -> Any:
    """Images (first 2-D image array) with the state trajectory drawn over them; one column per class when
    the dataset has labels, so the variation within a class shows; a last row with stacked views."""
    info = ds.info
    image = next((s for s in info.arrays if s.role == "image" and len(s.shape) == 2), None)
    views = next((s for s in info.arrays if s.role == "image" and len(s.shape) == 3), None)
    state = next((s for s in info.arrays if s.role == "state"), None)
    label = next((s for s in info.arrays if s.role == "label"), None)
    if image is None:
        raise ValueError(f"{ds.path}: no 2-D image array to preview")
    rng = np.random.default_rng(seed)
    if label is not None:
        labels = ds.read(label.name)
        classes = np.unique(labels)
        rows = max(1, count // len(classes))
        grid = np.stack([rng.choice(np.flatnonzero(labels == c), rows, replace=False) for c in classes], 1)
    else:
        picks = _pick(len(ds), count, seed)
        cols = min(10, len(picks))
        grid = np.full((-(-len(picks) // cols), cols), -1)
        grid.flat[: len(picks)] = picks
    extra = 1 if views is not None else 0
    fig, axes = plt.subplots(grid.shape[0] + extra, grid.shape[1], squeeze=False,
                             figsize=(1.2 * grid.shape[1], 1.25 * (grid.shape[0] + extra)))
    for ax in axes.flat:
        ax.axis("off")
    for ax, i in zip(axes.flat, grid.flat):
        if i < 0:
            continue
        ax.imshow(ds.read(image.name, int(i)), cmap="gray", vmin=0, vmax=255)
        if state is not None:
            traj = ds.read(state.name, int(i))
            ax.plot(traj[:, 0], traj[:, 1], color="tab:red", lw=0.7)
            ax.plot(traj[0, 0], traj[0, 1], "o", color="tab:orange", ms=2.5)
    if label is not None:
        for ax, c in zip(axes[0], classes):
            ax.set_title(str(c), fontsize=8, pad=2)
    if views is not None:
        k = views.shape[0]
        for j, ax in enumerate(axes[-1]):
            sample = int(grid[0, j // k]) if j // k < grid.shape[1] else -1
            if sample < 0 or j >= k * (grid.shape[1] // k):
                continue
            ax.imshow(ds.read(views.name, sample)[j % k], cmap="gray", vmin=0, vmax=255)
            ax.set_title(f"view {j % k + 1}", fontsize=6, pad=1)
    what = f"{image.name} with {state.name} (red; start orange)" if state is not None else image.name
    below = f"; last row: {views.name} of the top row's first samples" if views is not None else ""
    fig.suptitle(f"{info.builder}: {what}{below}", fontsize=8)
    return fig


def _episode_plots(ds: StoredDataset, count: int, seed: int, plt: Any) -> Any:
    """One panel per numeric state-like array, its dimensions over time, for a few episodes."""
    info = ds.info
    arrays = [s for s in info.arrays if s.role in ("state", "action") or (s.role is None and len(s.shape) == 1)][:6]
    if not arrays:
        raise ValueError(f"{ds.path}: no per-step vector arrays to plot")
    picks = _pick(len(ds), min(count, 8), seed)
    fig, axes = plt.subplots(len(arrays), 1, figsize=(8, 1.8 * len(arrays)), squeeze=False, sharex=True)
    for i in picks:
        steps, _ = ds.episode(int(i), [s.name for s in arrays])
        t = np.arange(len(next(iter(steps.values())))) / info.fps
        for ax, spec in zip(axes[:, 0], arrays):
            ax.plot(t, steps[spec.name].reshape(len(t), -1), lw=0.8, alpha=0.8)
    for ax, spec in zip(axes[:, 0], arrays):
        ax.set_ylabel(f"{spec.name}\n[{spec.unit}]", fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{info.builder}: {len(picks)} episodes", fontsize=9)
    return fig
