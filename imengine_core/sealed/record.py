"""The sealed evaluation record: what the simulated editor depicted.

The simulated goal editor writes, per edit, the valid goal it sampled, the pose
and scale it actually depicted, the depicted target mask, the anchor pose it
depicted (different from the true one only under the ``anchor_altered`` fault),
the image shift and the fault modes. It is one JSON file in a folder the caller
gives. Only ``imengine_core/evaluation`` reads it back: perception, physics and
trajectory code never receive it.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_json
from ..errors import ImEngineError

RECORD_FILE = "evaluation_record.json"
RECORD_VERSION = 1


class RecordError(ImEngineError, ValueError):
    """An evaluation record is missing or malformed."""


@dataclass(frozen=True)
class EvaluationRecord:
    """Ground truth of one simulated edit.

    Attributes:
        task: ``goal`` or ``grasp``.
        relation: goal relation name (goal edits).
        T_wo_goal: ``(4, 4)`` the valid goal pose sampled from the relation (before depiction error).
        T_wo_depicted: ``(4, 4)`` the pose the target is drawn at in the edited image.
        scale: uniform scale of the drawn target about its object-frame origin.
        T_wa: ``(4, 4)`` the true anchor pose (the simulator's).
        T_wa_depicted: ``(4, 4)`` the anchor pose drawn in the edited image.
        target_mask: ``(H, W) bool`` visible target pixels in the edited image (after any image shift).
        image_shift_px: ``(2,)`` [dx, dy] translation of the whole image [px].
        faults: names of the fault modes applied (``anchor_altered``, ``wrong_relation``, ``infeasible_goal``,
            ``image_shift``).
        infeasible: ``""``, ``"penetrate"``, ``"float"`` or ``"unstable"``.
        goal_penetration_m: penetration [m] of the depicted target (scaled) with the anchor/scene.
        photometric: the drawn photometric parameters.
        extra: other JSON-serialisable facts.
    """

    task: str
    relation: str
    T_wo_goal: np.ndarray
    T_wo_depicted: np.ndarray
    scale: float
    T_wa: np.ndarray
    T_wa_depicted: np.ndarray
    target_mask: np.ndarray
    image_shift_px: np.ndarray = field(default_factory=lambda: np.zeros(2))
    faults: tuple[str, ...] = ()
    infeasible: str = ""
    goal_penetration_m: float = 0.0
    photometric: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "version": RECORD_VERSION,
            "task": self.task,
            "relation": self.relation,
            "T_wo_goal": np.asarray(self.T_wo_goal, dtype=float).tolist(),
            "T_wo_depicted": np.asarray(self.T_wo_depicted, dtype=float).tolist(),
            "scale": float(self.scale),
            "T_wa": np.asarray(self.T_wa, dtype=float).tolist(),
            "T_wa_depicted": np.asarray(self.T_wa_depicted, dtype=float).tolist(),
            "target_mask": encode_mask(self.target_mask),
            "image_shift_px": np.asarray(self.image_shift_px, dtype=float).tolist(),
            "faults": list(self.faults),
            "infeasible": self.infeasible,
            "goal_penetration_m": float(self.goal_penetration_m),
            "photometric": self.photometric,
            "extra": self.extra,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "EvaluationRecord":
        try:
            if d.get("version") != RECORD_VERSION:
                raise RecordError(f"record version {d.get('version')!r} is not {RECORD_VERSION}")
            return cls(
                task=str(d["task"]),
                relation=str(d["relation"]),
                T_wo_goal=_T(d, "T_wo_goal"),
                T_wo_depicted=_T(d, "T_wo_depicted"),
                scale=float(d["scale"]),
                T_wa=_T(d, "T_wa"),
                T_wa_depicted=_T(d, "T_wa_depicted"),
                target_mask=decode_mask(d["target_mask"]),
                image_shift_px=np.asarray(d.get("image_shift_px", [0.0, 0.0]), dtype=float),
                faults=tuple(d.get("faults", ())),
                infeasible=str(d.get("infeasible", "")),
                goal_penetration_m=float(d.get("goal_penetration_m", 0.0)),
                photometric=dict(d.get("photometric", {})),
                extra=dict(d.get("extra", {})),
            )
        except KeyError as e:
            raise RecordError(f"evaluation record lacks field {e.args[0]!r}") from None


def _T(d: dict, key: str) -> np.ndarray:
    T = np.asarray(d[key], dtype=float)
    if T.shape != (4, 4):
        raise RecordError(f"evaluation record field '{key}' must be 4x4, got shape {T.shape}")
    return T


def encode_mask(mask: np.ndarray) -> dict:
    """A boolean ``(H, W)`` mask as ``{shape, bits}`` (bit-packed, base64)."""
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise RecordError(f"target_mask must be (H, W), got shape {m.shape}")
    return {"shape": list(m.shape), "bits": base64.b64encode(np.packbits(m.ravel()).tobytes()).decode("ascii")}


def decode_mask(d: dict) -> np.ndarray:
    """Inverse of ``encode_mask``."""
    h, w = (int(x) for x in d["shape"])
    bits = np.frombuffer(base64.b64decode(d["bits"]), dtype=np.uint8)
    return np.unpackbits(bits, count=h * w).astype(bool).reshape(h, w)


def write_record(folder: str | Path, record: EvaluationRecord) -> Path:
    """Writes ``record`` atomically to ``folder/evaluation_record.json``; returns the path."""
    return atomic_write_json(Path(folder) / RECORD_FILE, record.to_dict())


def read_record(folder: str | Path) -> EvaluationRecord:
    """Reads the record that ``write_record`` wrote to ``folder``."""
    path = Path(folder) / RECORD_FILE
    if not path.exists():
        raise RecordError(f"no evaluation record at {path}")
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise RecordError(f"{path}: not valid JSON: {e}") from None
    return EvaluationRecord.from_dict(d)
