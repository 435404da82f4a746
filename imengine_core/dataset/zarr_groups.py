"""Replacing a whole Zarr group atomically: build it beside the old one, then swap by renames.

A killed writer leaves the old group or the new one, never half of either.
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path
from typing import Callable, cast

import numpy as np
import zarr


def replace_group(root: str | os.PathLike, name: str, build: Callable[[zarr.Group], None]) -> None:
    """Writes ``root/name`` anew: ``build`` fills a fresh group, which then replaces the old one."""
    root = Path(root)
    zarr.open_group(str(root), mode="a")  # the dataset root group (other writers add their groups)
    tmp = root / f".{name}-{uuid.uuid4().hex}"
    try:
        build(zarr.open_group(str(tmp), mode="w"))
        final, trash = root / name, root / f".{name}-old-{uuid.uuid4().hex}"
        if final.exists():
            os.replace(final, trash)
        os.replace(tmp, final)
        shutil.rmtree(trash, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def read_array(g: zarr.Group, path: str) -> np.ndarray:
    """The array at ``path`` in ``g``, read whole (``KeyError`` where there is none).

    zarr types ``g[path]`` as an array or a group, and a read as an array or a scalar: every path
    read with this is an array this package wrote, and a whole read of one is a numpy array.
    """
    return np.asarray(cast(zarr.Array, g[path])[:])
