"""Pinhole camera model and back-projection.

Camera frame C follows OpenCV: x right, y down, z forward (along the optical
axis). Depth ``D(u)`` is z-depth in [m]. ``T_cw`` maps world points into the
camera frame; ``T_wc = inv(T_cw)``. Back-projection of pixel ``u = (u, v)``:
``p_w = T_wc · D(u) K⁻¹ [u, v, 1]ᵀ``, with pixel centres at integer + 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .se3 import inv_T, transform_points

# MuJoCo cameras look down their -z axis with y up; OpenCV looks down +z with y down.
# R_mj_cv maps OpenCV camera axes into MuJoCo camera axes (a rotation of pi about x).
R_MJ_FROM_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Camera:
    """Intrinsics and extrinsics of a rendered view.

    Attributes:
        K: ``(3, 3)`` intrinsic matrix in pixels.
        T_cw: ``(4, 4)`` world-to-camera transform (OpenCV camera axes).
        width: image width in [px].
        height: image height in [px].
    """

    K: np.ndarray
    T_cw: np.ndarray
    width: int
    height: int

    @property
    def T_wc(self) -> np.ndarray:
        return inv_T(self.T_cw)

    @property
    def fovy_deg(self) -> float:
        return float(np.degrees(2.0 * np.arctan(self.height / (2.0 * self.K[1, 1]))))

    def to_dict(self) -> dict:
        return {
            "K": np.asarray(self.K).tolist(),
            "T_cw": np.asarray(self.T_cw).tolist(),
            "width": int(self.width),
            "height": int(self.height),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Camera":
        return cls(
            K=np.asarray(d["K"], dtype=float),
            T_cw=np.asarray(d["T_cw"], dtype=float),
            width=int(d["width"]),
            height=int(d["height"]),
        )

    def project(self, p_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Projects world points ``(N, 3)`` to pixels ``(N, 2)``; also returns z-depth ``(N,)``."""
        p_c = transform_points(self.T_cw, p_w)
        z = p_c[:, 2]
        uv = (p_c @ self.K.T)[:, :2] / np.maximum(z[:, None], 1e-12)
        return uv, z


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Pinhole K with square pixels and the principal point at the image centre."""
    f = 0.5 * height / np.tan(np.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def pixel_grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates ``(H, W)`` each: ``u = col + 0.5``, ``v = row + 0.5``."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return u, v


def backproject(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Back-projects z-depth ``(H, W)`` [m] into camera-frame points ``(N, 3)``.

    Args:
        depth: z-depth along the optical axis in [m].
        K: ``(3, 3)`` intrinsics.
        mask: optional boolean ``(H, W)``; default all pixels with finite positive depth.
    """
    depth = np.asarray(depth, dtype=float)
    if depth.ndim != 2:
        raise ValueError(f"depth must have shape (H, W), got {depth.shape}")
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        if mask.shape != depth.shape:
            raise ValueError(f"mask shape {mask.shape} != depth shape {depth.shape}")
        valid &= mask.astype(bool)
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols]
    x = (cols + 0.5 - K[0, 2]) * z / K[0, 0]
    y = (rows + 0.5 - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def backproject_world(depth: np.ndarray, camera: Camera, mask: np.ndarray | None = None) -> np.ndarray:
    """Back-projects z-depth into world-frame points ``(N, 3)``: ``p_w = T_wc · p_c``."""
    return transform_points(camera.T_wc, backproject(depth, camera.K, mask))
