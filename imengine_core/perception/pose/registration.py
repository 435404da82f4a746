"""Rigid registration: Kabsch inside a 3-point RANSAC, and point-to-point ICP (Open3D)."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from ...geometry.kabsch import kabsch
from ...geometry.se3 import transform_points
from .cloud import o3d_cloud

REG = o3d.pipelines.registration


def ransac_kabsch(A: np.ndarray, B: np.ndarray, thr: float, iters: int, rng: np.random.Generator):
    """Kabsch inside a 3-point RANSAC; returns ``(RigidFit | None, inlier mask)``.

    The minimal-sample hypotheses are solved together (batched SVD, same
    reflection guard as ``geometry.kabsch``); the consensus set is refit with ``kabsch``.
    """
    n = len(A)
    if n < 3:
        return None, np.zeros(n, bool)
    idx = np.stack([rng.choice(n, 3, replace=False) for _ in range(iters)])
    a, b = A[idx], B[idx]  # (I, 3, 3)
    a0, b0 = a - a.mean(1, keepdims=True), b - b.mean(1, keepdims=True)
    H = a0.transpose(0, 2, 1) @ b0
    U, _, Vt = np.linalg.svd(H)
    V = Vt.transpose(0, 2, 1)
    d = np.sign(np.linalg.det(V @ U.transpose(0, 2, 1)))
    D = np.zeros((iters, 3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    R = V @ D @ U.transpose(0, 2, 1)
    t = b.mean(1) - np.einsum("kij,kj->ki", R, a.mean(1))
    res = np.linalg.norm(np.einsum("kij,nj->kni", R, A) + t[:, None] - B[None], axis=2)
    counts = (res < thr).sum(1)
    best = res[int(np.argmax(counts))] < thr
    if best.sum() < 3:
        return None, best
    for _ in range(2):
        f = kabsch(A[best], B[best])
        inl = np.linalg.norm(transform_points(f.T, A) - B, axis=1) < thr
        if inl.sum() < 3:
            break
        best = inl
    return kabsch(A[best], B[best]), best


def icp(source: np.ndarray, target: np.ndarray, T_init: np.ndarray, dist: float, iters: int = 50):
    """Point-to-point ICP (Open3D); returns the ``RegistrationResult``."""
    return REG.registration_icp(
        o3d_cloud(source), o3d_cloud(target), dist, T_init,
        REG.TransformationEstimationPointToPoint(), REG.ICPConvergenceCriteria(max_iteration=iters),
    )


def icp_to(source: np.ndarray, target: o3d.geometry.PointCloud, T_init: np.ndarray, dist: float,
           iters: int) -> np.ndarray:
    """``(4, 4)`` pose of point-to-point ICP of ``source`` points onto an Open3D cloud built once."""
    r = REG.registration_icp(o3d_cloud(source), target, dist, T_init, REG.TransformationEstimationPointToPoint(),
                             REG.ICPConvergenceCriteria(max_iteration=iters))
    return np.asarray(r.transformation).copy()
