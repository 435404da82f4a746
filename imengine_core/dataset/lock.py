"""The dataset lock: one writer at a time into ``OUT/dataset.zarr``.

Scenes finish in parallel (threads of one flow, or Dask worker processes) and their write
stages add groups to the same zarr store, whose metadata updates are not safe against
concurrent writers. Every stage that writes to the dataset holds this lock while it does.
"""

from __future__ import annotations

import fcntl
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_FILE = ".dataset.lock"


@contextmanager
def file_lock(path: str | Path) -> Iterator[None]:
    """Holds an exclusive ``flock`` on ``path`` (created if absent), across threads and processes.

    Each call opens the file anew, so every holder is its own ``flock`` owner: two threads
    of one process exclude each other as two processes do.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def dataset_lock(out: str | Path):
    """The lock of the dataset under the output folder ``out`` (``OUT/.dataset.lock``)."""
    return file_lock(Path(out) / LOCK_FILE)
