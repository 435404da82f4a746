"""Rigid transforms as 4x4 homogeneous matrices.

Convention: ``T_xy`` maps points expressed in frame ``y`` to frame ``x``
(``p_x = T_xy @ p_y``). Quaternions are scalar-first ``(w, x, y, z)``, the
order MuJoCo uses.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation


def make_T(R: ArrayLike | None = None, t: ArrayLike | None = None) -> np.ndarray:
    """Builds a 4x4 transform from a rotation ``(3, 3)`` and a translation ``(3,)`` in [m]."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=float)
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float)
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (``T_yx`` from ``T_xy``)."""
    T = _check_T(T)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def transform_points(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Applies ``T`` to points ``(*, 3)``; returns ``(*, 3)``."""
    T = _check_T(T)
    p = np.asarray(p, dtype=float)
    if p.shape[-1] != 3:
        raise ValueError(f"points must have shape (*, 3), got {p.shape}")
    return p @ T[:3, :3].T + T[:3, 3]


def quat_wxyz_from_R(R: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` to unit quaternion ``(w, x, y, z)`` with ``w >= 0``."""
    xyzw = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    q = np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]])
    return q if q[0] >= 0 else -q


def R_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` to rotation matrix ``(3, 3)``."""
    q = np.asarray(q, dtype=float)
    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def T_from_pos_quat(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """Transform from a position [m] and a ``(w, x, y, z)`` quaternion."""
    return make_T(R_from_quat_wxyz(quat_wxyz), pos)


def rot_axis_angle(axis: ArrayLike, angle: float) -> np.ndarray:
    """Rotation matrix about ``axis`` (normalised here) by ``angle`` in [rad]."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return Rotation.from_rotvec(a * angle).as_matrix()


def rot_x(a: float) -> np.ndarray:
    return rot_axis_angle([1.0, 0.0, 0.0], a)


def rot_y(a: float) -> np.ndarray:
    return rot_axis_angle([0.0, 1.0, 0.0], a)


def rot_z(a: float) -> np.ndarray:
    return rot_axis_angle([0.0, 0.0, 1.0], a)


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix in [rad], in ``[0, pi]``."""
    c = (np.trace(np.asarray(R)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Translation error in [m] and rotation error in [deg] between two poses."""
    T_a, T_b = _check_T(T_a), _check_T(T_b)
    dt = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dR = T_a[:3, :3].T @ T_b[:3, :3]
    return dt, float(np.degrees(rotation_angle(dR)))


def pose_error_rotvec(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """``pose_error`` with the angle taken from the rotation vector: exact near zero, where the arccos
    of the trace rounds angles below about 1e-6 deg to 0 (IK convergence tests and residuals)."""
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dr = float(np.degrees(Rotation.from_matrix(T_a[:3, :3].T @ T_b[:3, :3]).magnitude()))
    return dp, dr


def pos_quat_from_T(T: np.ndarray) -> np.ndarray:
    """``(7,)`` position [m] and ``(w, x, y, z)`` quaternion of a transform (inverse of ``T_from_pos_quat``)."""
    return np.concatenate([T[:3, 3], quat_wxyz_from_R(T[:3, :3])])


def _check_T(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"transform must have shape (4, 4), got {T.shape}")
    return T
