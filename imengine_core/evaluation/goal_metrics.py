"""Perception accuracy of a goal scene against what the simulated editor depicted."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry.se3 import pose_error
from ..sealed.record import EvaluationRecord


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def symmetric_rotation_error_deg(R_true: np.ndarray, R_est: np.ndarray, axis_o: np.ndarray | None,
                                 order: int = 0) -> float:
    """Rotation error [deg] up to a rotational symmetry about an object-frame axis.

    With ``order = 0`` (continuous symmetry) the error is the angle between the
    axis as the two rotations place it, ``acos(R_true a · R_est a)``: the smallest
    rotation relating them once any turn about the axis is allowed. With ``order = n``
    the error is ``min_k angle(R_trueᵀ R_est R_a(2πk/n))``. ``axis_o = None`` is the plain
    geodesic error.

    Args:
        R_true: ``(3, 3)`` true object-to-world rotation.
        R_est: ``(3, 3)`` estimated rotation.
        axis_o: ``(3,)`` symmetry axis in the object frame, or ``None``.
        order: ``0`` continuous, ``n ≥ 1`` discrete ``n``-fold.
    """
    R_true, R_est = np.asarray(R_true, float), np.asarray(R_est, float)
    if axis_o is None or order == 1:
        return float(np.degrees(Rotation.from_matrix(R_true.T @ R_est).magnitude()))
    a = np.asarray(axis_o, float)
    a = a / np.linalg.norm(a)
    if order == 0:
        return float(np.degrees(np.arccos(np.clip((R_true @ a) @ (R_est @ a), -1.0, 1.0))))
    if order < 0:
        raise ValueError(f"symmetry order must be >= 0, got {order}")
    rel = Rotation.from_matrix(R_true.T @ R_est)
    turns = Rotation.from_rotvec(np.outer(2 * np.pi * np.arange(order) / order, a))
    return float(np.degrees(min((rel * t).magnitude() for t in turns)))


def symmetry_of(annotations) -> tuple[np.ndarray | None, int]:
    """``(axis, order)`` from an asset's annotations (``axes['symmetry_axis']``, ``scalars['symmetry_order']``),
    ``(None, 1)`` for an asset without a declared symmetry."""
    if annotations is None or "symmetry_axis" not in annotations.axes:
        return None, 1
    return np.asarray(annotations.axes["symmetry_axis"], float), int(annotations.scalars.get("symmetry_order", 0))


def goal_perception_metrics(
    record: EvaluationRecord,
    T_wo: np.ndarray,
    mask: np.ndarray,
    depth_aligned: np.ndarray,
    depth_true: np.ndarray | None,
    annotations=None,
) -> dict[str, float]:
    """Errors of the perceived pose, mask and aligned depth.

    ``rotation_error_deg`` is symmetry-aware: for a target whose annotations declare a
    rotational symmetry (``axes['symmetry_axis']``, ``scalars['symmetry_order']``: 0
    continuous, n discrete) the rotation about that axis, which the image does not show,
    is not counted (``symmetric_rotation_error_deg``). ``rotation_error_raw_deg`` is the
    plain geodesic error. The translation error is of the object-frame origin, which
    lies on the symmetry axis of the symmetric goal targets.

    Args:
        record: the sealed record of the edit (the depicted pose and mask).
        T_wo: ``(4, 4)`` the perceived pose.
        mask: ``(H, W)`` the perceived target mask.
        depth_aligned: ``(H, W)`` aligned depth [m].
        depth_true: ``(H, W)`` true depth of the edited scene [m] (simulated edits), or ``None``.
        annotations: the target's ``Annotations`` (symmetry), or ``None`` (no symmetry).

    Returns:
        ``rotation_error_deg`` (symmetry-aware), ``rotation_error_raw_deg``, ``translation_error_mm``, ``mask_iou`` and
        ``depth_alignment_mae_mm`` (mean |aligned − true| on the depicted target pixels that have an estimate).
    """
    dt, dr = pose_error(record.T_wo_depicted, T_wo)
    axis, order = symmetry_of(annotations)
    out = {
        "rotation_error_deg": symmetric_rotation_error_deg(record.T_wo_depicted[:3, :3], np.asarray(T_wo)[:3, :3],
                                                           axis, order),
        "rotation_error_raw_deg": float(dr),
        "translation_error_mm": float(dt * 1000.0),
        "mask_iou": mask_iou(mask, record.target_mask),
    }
    if depth_true is not None:
        m = np.asarray(record.target_mask, bool) & (depth_true > 0) & np.isfinite(depth_aligned)  # holes: no estimate
        out["depth_alignment_mae_mm"] = (float(np.abs(depth_aligned[m] - depth_true[m]).mean() * 1000.0) if m.any()
                                         else float("nan"))
    return out


PERCEPTION_FIGURES = ("rotation_error_deg", "translation_error_mm", "mask_iou", "depth_alignment_mae_mm")


def _stats(values: list) -> dict:
    """Median, 90th percentile and count of the finite values (``None`` skipped)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not len(v):
        return {"median": None, "p90": None, "n": 0}
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "n": int(len(v))}


def perception_summary(rows: list[dict]) -> dict:
    """``{task | "overall": {"scenes", "failed", figure: {"median", "p90", "n"}}}`` over per-scene perception
    rows (``scene``, ``ok``, the ``PERCEPTION_FIGURES`` and ``seconds``); the task is the scene id's prefix."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["scene"].rsplit("-", 1)[0], []).append(r)
    groups["overall"] = rows
    return {g: {"scenes": len(rs), "failed": sum(not r["ok"] for r in rs),
                **{k: _stats([r[k] for r in rs]) for k in (*PERCEPTION_FIGURES, "seconds")}}
            for g, rs in groups.items()}
