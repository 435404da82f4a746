"""Perception accuracy of a goal scene against what the simulated editor depicted."""

from __future__ import annotations

import numpy as np

from ..geometry.se3 import pose_error
from .record import EvaluationRecord


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def goal_perception_metrics(
    record: EvaluationRecord,
    T_wo: np.ndarray,
    mask: np.ndarray,
    depth_aligned: np.ndarray,
    depth_true: np.ndarray | None,
) -> dict[str, float]:
    """Errors of the perceived pose, mask and aligned depth.

    Args:
        record: the sealed record of the edit (the depicted pose and mask).
        T_wo: ``(4, 4)`` the perceived pose.
        mask: ``(H, W)`` the perceived target mask.
        depth_aligned: ``(H, W)`` aligned depth [m].
        depth_true: ``(H, W)`` true depth of the edited scene [m] (simulated edits), or ``None``.

    Returns:
        ``rotation_error_deg``, ``translation_error_mm``, ``mask_iou`` and
        ``depth_alignment_mae_mm`` (mean |aligned − true| on the depicted target pixels).
    """
    dt, dr = pose_error(record.T_wo_depicted, T_wo)
    out = {
        "rotation_error_deg": float(dr),
        "translation_error_mm": float(dt * 1000.0),
        "mask_iou": mask_iou(mask, record.target_mask),
    }
    if depth_true is not None:
        m = np.asarray(record.target_mask, bool) & (depth_true > 0)
        out["depth_alignment_mae_mm"] = float(np.abs(depth_aligned[m] - depth_true[m]).mean() * 1000.0) if m.any() else float("nan")
    return out
