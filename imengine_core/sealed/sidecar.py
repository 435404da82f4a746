"""The sealed edit sidecar: the edited scene's true depth, written by the simulated editors.

The simulated monocular depth has to derive its estimate from the scene the edited image
shows, which no real editor could give. The simulated editors therefore write that scene's
z-depth next to their sealed evaluation record (``sealed/record.py``), in the folder the
caller gives (the build's ``OUT/evaluation/<id>/``), never in the scene folder that
perception reads. Only the simulated depth (``simulated/depth.py``) and evaluation read it.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_write_bytes
from .record import RecordError

SIDECAR_FILE = "edit_sidecar.npz"
SIDECAR_DEPTH_KEY = "depth"


def write_sidecar(folder: str | Path, sidecar: Mapping[str, np.ndarray]) -> Path:
    """Writes ``sidecar`` (name -> array) atomically to ``folder/edit_sidecar.npz``; returns the path."""
    buf = io.BytesIO()
    # ``Any`` values: numpy's stub types ``**kwds`` against ``allow_pickle: bool`` too.
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in sidecar.items()}
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(Path(folder) / SIDECAR_FILE, buf.getvalue())


def read_sidecar(folder: str | Path) -> dict[str, np.ndarray]:
    """Reads the sidecar that ``write_sidecar`` wrote to ``folder``.

    Raises:
        RecordError: there is none.
    """
    path = Path(folder) / SIDECAR_FILE
    if not path.exists():
        raise RecordError(f"no edit sidecar at {path}")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
