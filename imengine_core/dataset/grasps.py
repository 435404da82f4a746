"""Validated grasps in Zarr: ``dataset.zarr/grasps/``, one row per scene, keyed by scene id.

Arrays (N rows): ``scene_id``, ``category``, ``object_kind``, ``object_params`` (JSON text of the
asset generator's params) ``(N,) str``; ``T_wo (N, 4, 4)`` object pose at the start; ``T_wr (N, 4, 4)``
ShadowHand wrist (palm) pose; ``q_pre``, ``q_post`` ``(N, nq)`` [rad]; ``lift_height (N,)`` [m];
``tip_contacts (N, 5)`` bool (thumb..little fingertip touches the object after the lift);
``contact_counts (N, 6)`` hand-object contacts per finger (thumb..little, palm);
``functional (N,)`` bool and ``functional_reason (N,) str``; ``reward (N,)``.
Writes rebuild the group beside the old one and swap it in with renames (a killed
writer leaves one or the other); writing a scene id again replaces its row.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from .zarr_groups import read_array, replace_group

GROUP = "grasps"
_STR_KEYS = ("scene_id", "category", "object_kind", "object_params", "functional_reason")
_FLOAT_KEYS = ("T_wo", "T_wr", "q_pre", "q_post", "lift_height", "reward")
_BOOL_KEYS = ("tip_contacts", "functional")
_INT_KEYS = ("contact_counts",)


@dataclass(frozen=True)
class GraspRow:
    """One validated grasp (see the module docstring for units and shapes)."""

    scene_id: str
    category: str
    object_kind: str
    object_params: dict
    T_wo: np.ndarray
    T_wr: np.ndarray
    q_pre: np.ndarray
    q_post: np.ndarray
    lift_height: float
    tip_contacts: np.ndarray
    contact_counts: np.ndarray
    functional: bool
    functional_reason: str
    reward: float

    def __post_init__(self):
        for name, shape in (("T_wo", (4, 4)), ("T_wr", (4, 4)), ("tip_contacts", (5,)), ("contact_counts", (6,))):
            if np.asarray(getattr(self, name)).shape != shape:
                raise ValueError(f"GraspRow.{name} must have shape {shape}, "
                                 f"got {np.asarray(getattr(self, name)).shape}")
        if np.asarray(self.q_pre).shape != np.asarray(self.q_post).shape or np.asarray(self.q_pre).ndim != 1:
            raise ValueError("GraspRow.q_pre and q_post must be 1-D of the same length")


def read_grasps(root: str | os.PathLike) -> dict[str, np.ndarray]:
    """All rows as arrays (empty arrays when there is no ``grasps/`` group yet)."""
    path = Path(root) / GROUP
    if not (path / "zarr.json").is_file():
        out = {k: np.zeros(0, str) for k in _STR_KEYS}
        out.update(T_wo=np.zeros((0, 4, 4)), T_wr=np.zeros((0, 4, 4)), q_pre=np.zeros((0, 0)),
                   q_post=np.zeros((0, 0)), lift_height=np.zeros(0), reward=np.zeros(0),
                   tip_contacts=np.zeros((0, 5), bool), functional=np.zeros(0, bool),
                   contact_counts=np.zeros((0, 6), np.int64))
        return out
    g = zarr.open_group(str(path), mode="r")
    out = {k: read_array(g, k) for k in (*_STR_KEYS, *_FLOAT_KEYS, *_BOOL_KEYS, *_INT_KEYS)}
    for k in _STR_KEYS:
        out[k] = np.array([str(v) for v in out[k]], dtype=str)
    return out


def write_grasp(root: str | os.PathLike, row: GraspRow) -> None:
    """Adds or replaces the grasp of ``row.scene_id``."""
    old = read_grasps(root)
    keep = old["scene_id"] != row.scene_id
    rows = {k: list(v[keep]) for k, v in old.items()}
    new: dict[str, Any] = {
        "scene_id": row.scene_id, "category": row.category, "object_kind": row.object_kind,
        "object_params": json.dumps(row.object_params, sort_keys=True), "functional_reason": row.functional_reason,
        "T_wo": np.asarray(row.T_wo, float), "T_wr": np.asarray(row.T_wr, float),
        "q_pre": np.asarray(row.q_pre, float), "q_post": np.asarray(row.q_post, float),
        "lift_height": float(row.lift_height), "reward": float(row.reward),
        "tip_contacts": np.asarray(row.tip_contacts, bool), "functional": bool(row.functional),
        "contact_counts": np.asarray(row.contact_counts, np.int64),
    }
    if rows["q_pre"] and len(rows["q_pre"][0]) != len(new["q_pre"]):
        raise ValueError(f"GraspRow.q_pre: {len(new['q_pre'])} joints, the dataset has {len(rows['q_pre'][0])}")
    for k, v in new.items():
        rows[k].append(v)
    def build(g) -> None:
        n = len(rows["scene_id"])
        for k in _STR_KEYS:
            a = g.create_array(k, shape=(n,), dtype=str, chunks=(max(1, n),))
            a[:] = np.array(rows[k], dtype=object)
        for k, dt in [(k, np.float64) for k in _FLOAT_KEYS] + [(k, bool) for k in _BOOL_KEYS] + \
                [(k, np.int64) for k in _INT_KEYS]:
            g.create_array(k, data=np.asarray(rows[k], dtype=dt))

    replace_group(root, GROUP, build)
