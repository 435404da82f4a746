"""Stratified Hopf-fibration grid on SO(3) (Yershova et al., 2010).

SO(3) is a circle bundle over S²: a rotation ``R`` is a base point
``s = R e_z`` on S² (the direction the object's z axis points) and an angle
``psi`` on the fibre (the in-plane rotation about ``s``). A stratified grid takes
an even set of base points and an even set of fibre angles and combines them,
``R = R_z(phi) R_y(theta) R_z(psi)`` with ``(theta, phi)`` the spherical
coordinates of ``s``. The default 6 × 8 = 48 rotations are the grid the goal
pose estimator renders templates from.

Base points: 6 points are the octahedral stratification (the vertices of the
octahedron, the equal-area 6-cell partition of S², playing the role of a coarse
HEALPix level); any other count uses a Fibonacci lattice.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def sphere_points(n: int) -> np.ndarray:
    """Evenly spread unit vectors ``(n, 3)`` on S².

    Args:
        n: number of points (6 gives the octahedron vertices).
    """
    if n < 1:
        raise ValueError(f"n_sphere must be >= 1, got {n}")
    if n == 6:
        return np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=float)
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    r = np.sqrt(1.0 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def hopf_grid(n_sphere: int = 6, n_inplane: int = 8) -> np.ndarray:
    """Stratified Hopf grid of ``n_sphere * n_inplane`` rotations.

    Args:
        n_sphere: base points on S².
        n_inplane: fibre angles, ``psi = 2 pi k / n_inplane``.

    Returns:
        ``(n_sphere * n_inplane, 3, 3)`` proper rotation matrices, grouped by base point.
    """
    if n_inplane < 1:
        raise ValueError(f"n_inplane must be >= 1, got {n_inplane}")
    s = sphere_points(n_sphere)
    theta = np.arccos(np.clip(s[:, 2], -1.0, 1.0))
    phi = np.arctan2(s[:, 1], s[:, 0])
    psi = 2.0 * np.pi * np.arange(n_inplane) / n_inplane
    eul = np.stack(
        [np.repeat(phi, n_inplane), np.repeat(theta, n_inplane), np.tile(psi, n_sphere)], axis=1
    )
    return Rotation.from_euler("ZYZ", eul).as_matrix()


def geodesic_distances(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Pairwise rotation angles [rad] ``(Na, Nb)`` between two sets of rotations ``(N, 3, 3)``."""
    qa = Rotation.from_matrix(np.asarray(Ra)).as_quat()
    qb = Rotation.from_matrix(np.asarray(Rb)).as_quat()
    return 2.0 * np.arccos(np.clip(np.abs(qa @ qb.T), 0.0, 1.0))


def covering_radius(R: np.ndarray, n_samples: int = 20000, seed: int = 0) -> float:
    """Monte-Carlo estimate [rad] of the largest distance from any rotation to the grid ``R``."""
    probe = Rotation.random(n_samples, random_state=seed).as_matrix()
    return float(geodesic_distances(probe, R).min(axis=1).max())
