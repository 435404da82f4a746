"""Sealed ground truth of a simulated grasp edit: the hand the editor drew.

Only ``imengine_core/evaluation`` and the simulated hand estimator (the stand-in
for a learned hand model, which corrupts it as its "network output") read it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_json
from .record import RecordError, decode_mask, encode_mask

GRASP_RECORD_FILE = "grasp_record.json"


@dataclass(frozen=True)
class GraspRecord:
    """What the simulated grasp editor depicted.

    Attributes:
        category: grasp category (``power_drill``…).
        theta: ``(20,)`` hand joint angles [rad] (``assets/hand.py`` order).
        T_wh: ``(4, 4)`` hand frame in the world.
        joints_w: ``(21, 3)`` joints in the world [m].
        vertices_w: ``(V, 3)`` hand surface vertices in the world [m].
        T_wo: ``(4, 4)`` object pose.
        hand_mask: ``(H, W) bool`` visible hand pixels in the edited image.
        contacts: finger name → object regions its pad touches (within 3 mm).
        penetration_m: max depth [m] of hand vertices inside the object.
        photometric: drawn photometric parameters.
        extra: other JSON-serialisable facts.
    """

    category: str
    theta: np.ndarray
    T_wh: np.ndarray
    joints_w: np.ndarray
    vertices_w: np.ndarray
    T_wo: np.ndarray
    hand_mask: np.ndarray
    contacts: dict = field(default_factory=dict)
    penetration_m: float = 0.0
    photometric: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "task": "grasp", "category": self.category, "theta": np.asarray(self.theta).tolist(),
            "T_wh": np.asarray(self.T_wh).tolist(), "joints_w": np.asarray(self.joints_w).tolist(),
            "vertices_w": np.asarray(self.vertices_w).round(6).tolist(), "T_wo": np.asarray(self.T_wo).tolist(),
            "hand_mask": encode_mask(self.hand_mask), "contacts": self.contacts,
            "penetration_m": float(self.penetration_m), "photometric": self.photometric, "extra": self.extra,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "GraspRecord":
        try:
            return cls(
                category=str(d["category"]), theta=np.asarray(d["theta"], float), T_wh=np.asarray(d["T_wh"], float),
                joints_w=np.asarray(d["joints_w"], float), vertices_w=np.asarray(d["vertices_w"], float),
                T_wo=np.asarray(d["T_wo"], float), hand_mask=decode_mask(d["hand_mask"]),
                contacts=dict(d.get("contacts") or {}), penetration_m=float(d.get("penetration_m", 0.0)),
                photometric=dict(d.get("photometric") or {}), extra=dict(d.get("extra") or {}),
            )
        except KeyError as e:
            raise RecordError(f"grasp record: missing field {e}") from None


def write_grasp_record(folder: str | Path, record: GraspRecord) -> Path:
    """Writes ``record`` atomically to ``folder/grasp_record.json``."""
    return atomic_write_json(Path(folder) / GRASP_RECORD_FILE, record.to_dict())


def read_grasp_record(folder: str | Path) -> GraspRecord:
    """Reads the record ``write_grasp_record`` wrote to ``folder``."""
    path = Path(folder) / GRASP_RECORD_FILE
    if not path.exists():
        raise RecordError(f"no grasp record at {path}")
    try:
        return GraspRecord.from_dict(json.loads(path.read_text()))
    except json.JSONDecodeError as e:
        raise RecordError(f"{path}: not valid JSON: {e}") from None
