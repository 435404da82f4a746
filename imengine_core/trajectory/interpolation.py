"""Waypoints between poses and configurations: Cartesian interpolation, path resampling, joint segments."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..geometry.se3 import make_T, pose_error_rotvec


def interpolate_poses(T0: np.ndarray, T1: np.ndarray, step: float, step_rot_deg: float) -> list[np.ndarray]:
    """Poses from ``T0`` (excluded) to ``T1`` (included), linear in position, slerp in rotation, at most
    ``step`` [m] and ``step_rot_deg`` [deg] apart."""
    dp, dr = pose_error_rotvec(T0, T1)
    n = max(1, int(np.ceil(max(dp / step, dr / step_rot_deg))))
    sl = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    return [make_T(sl([s]).as_matrix()[0], (1 - s) * T0[:3, 3] + s * T1[:3, 3]) for s in np.linspace(0, 1, n + 1)[1:]]


def resample_path(poses: np.ndarray, step: float, step_rot_deg: float) -> list[np.ndarray]:
    """Keeps path poses so that consecutive kept poses are about ``step`` apart (first dropped, last always kept)."""
    out, last = [], poses[0]
    for T in poses[1:-1]:
        dp, dr = pose_error_rotvec(last, T)
        if dp >= step or dr >= step_rot_deg:
            out.append(T)
            last = T
    out.append(poses[-1])
    return out


def joint_segment(qa: np.ndarray, qb: np.ndarray, max_step: float) -> list[np.ndarray]:
    """Joint configurations from ``qa`` (excluded) to ``qb`` (included), at most ``max_step`` [rad] apart."""
    n = max(1, int(np.ceil(np.abs(qb - qa).max() / max_step)))
    return [qa + s * (qb - qa) for s in np.linspace(0, 1, n + 1)[1:]]
