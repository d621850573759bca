"""The episode store: schema, HDF5 writers and reader, torch / Hugging Face views, LeRobot export.

Knows nothing of models or simulators. See docs/reference/data-schema.md for the file layouts. The torch readers are
imported on first use, so storage code (and the dataset builders' workers) never pay for importing torch.
"""

from typing import Any

from mpil.data.schema import DATASET_FILE, SCHEMA_VERSION, ArraySpec, DatasetError, DatasetInfo
from mpil.data.store import StoredDataset, open_dataset, write_episodes, write_samples

_LAZY = {"EpisodeDataset", "SampleDataset", "to_hf_dataset"}

__all__ = [
    "DATASET_FILE", "SCHEMA_VERSION", "ArraySpec", "DatasetError", "DatasetInfo", "EpisodeDataset", "SampleDataset",
    "StoredDataset", "open_dataset", "to_hf_dataset", "write_episodes", "write_samples",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from mpil.data import loaders

        return getattr(loaders, name)
    raise AttributeError(f"module 'mpil.data' has no attribute {name!r}")
