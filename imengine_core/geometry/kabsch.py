"""Closed-form rigid registration (Kabsch / Procrustes) with the reflection guard.

Solves ``(R*, t*) = argmin_{R in SO(3), t} sum_i w_i ||B_i - (R A_i + t)||²``.
With centroids ``Ā, B̄`` and centred points ``Ã_i, B̃_i``:
``H = sum_i w_i Ã_i B̃_iᵀ = U Σ Vᵀ``, ``R* = V diag(1, 1, det(V Uᵀ)) Uᵀ``,
``t* = B̄ - R* Ā`` and the residual ``e = sqrt(sum_i w_i ||B_i - (R* A_i + t*)||² / sum_i w_i)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .se3 import make_T


@dataclass(frozen=True)
class RigidFit:
    """Result of a rigid registration.

    Attributes:
        T: ``(4, 4)`` transform mapping the source points A into the frame of B.
        rmse: (weighted) RMS residual [m].
        residuals: ``(N,)`` per-point residual norms [m].
    """

    T: np.ndarray
    rmse: float
    residuals: np.ndarray

    @property
    def R(self) -> np.ndarray:
        return self.T[:3, :3]

    @property
    def t(self) -> np.ndarray:
        return self.T[:3, 3]


def kabsch(A: np.ndarray, B: np.ndarray, weights: np.ndarray | None = None) -> RigidFit:
    """Best rigid transform ``B ≈ R A + t`` (never a reflection).

    Args:
        A: source points ``(N, 3)`` (e.g. object frame) [m].
        B: target points ``(N, 3)`` (e.g. world frame) [m], ``N >= 3`` for a unique rotation.
        weights: optional non-negative weights ``(N,)``.

    Returns:
        ``RigidFit`` with ``T = [R* | t*]`` and the residual.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or A.shape[1] != 3 or A.shape != B.shape:
        raise ValueError(f"A and B must both have shape (N, 3), got {A.shape} and {B.shape}")
    if len(A) < 3:
        raise ValueError(f"kabsch needs at least 3 point pairs, got {len(A)}")
    w = np.ones(len(A)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(A),) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be non-negative, shape (N,), with a positive sum")
    w = w / w.sum()
    a_bar = w @ A
    b_bar = w @ B
    H = (A - a_bar).T @ ((B - b_bar) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    V = Vt.T
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(V @ U.T)) or 1.0])
    R = V @ D @ U.T
    t = b_bar - R @ a_bar
    res = np.linalg.norm(B - (A @ R.T + t), axis=1)
    rmse = float(np.sqrt(w @ res**2))
    return RigidFit(make_T(R, t), rmse, res)
