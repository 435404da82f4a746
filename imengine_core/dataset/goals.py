"""Validated goals in Zarr: ``dataset.zarr/goals/``, one row per scene, keyed by scene id.

Arrays: ``scene_id (N,) str``, ``relation (N,) str``, ``T_wo (N, 4, 4)`` validated
goal pose, ``T_wa (N, 4, 4)`` anchor pose, ``translation_drift (N,)`` [m],
``rotation_drift (N,)`` [deg]. Writes rebuild the group beside the old one and
swap it in with renames (a killed writer leaves one or the other); writing a
scene id again replaces its row.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import zarr

from .zarr_groups import read_array, replace_group

GROUP = "goals"
_FLOAT_KEYS = ("T_wo", "T_wa", "translation_drift", "rotation_drift")
_STR_KEYS = ("scene_id", "relation")


def read_goals(root: str | os.PathLike) -> dict[str, np.ndarray]:
    path = Path(root) / GROUP
    if not (path / "zarr.json").is_file():
        return {"scene_id": np.zeros(0, str), "relation": np.zeros(0, str), "T_wo": np.zeros((0, 4, 4)),
                "T_wa": np.zeros((0, 4, 4)), "translation_drift": np.zeros(0), "rotation_drift": np.zeros(0)}
    g = zarr.open_group(str(path), mode="r")
    out = {k: read_array(g, k) for k in (*_STR_KEYS, *_FLOAT_KEYS)}
    for k in _STR_KEYS:  # zarr returns numpy's variable-width StringDType
        out[k] = np.array([str(v) for v in out[k]], dtype=str)
    return out


def write_goal(root: str | os.PathLike, scene_id: str, relation: str, T_wo: np.ndarray, T_wa: np.ndarray,
               translation_drift: float, rotation_drift: float) -> None:
    """Adds or replaces the goal of ``scene_id``."""
    old = read_goals(root)
    keep = old["scene_id"] != scene_id
    rows = {k: list(v[keep]) for k, v in old.items()}
    for k, v in (("scene_id", scene_id), ("relation", relation), ("T_wo", np.asarray(T_wo, float)),
                 ("T_wa", np.asarray(T_wa, float)), ("translation_drift", float(translation_drift)),
                 ("rotation_drift", float(rotation_drift))):
        rows[k].append(v)
    def build(g) -> None:
        n = len(rows["scene_id"])
        for k in _STR_KEYS:
            a = g.create_array(k, shape=(n,), dtype=str, chunks=(max(1, n),))
            a[:] = np.array(rows[k], dtype=object)
        for k in _FLOAT_KEYS:
            g.create_array(k, data=np.asarray(rows[k], dtype=np.float64))

    replace_group(root, GROUP, build)
