"""View selection: the paper's fixed 3/4 elevated front view, auto-distanced.

The camera looks along yaw ``180°`` (towards -x) and pitch ``45°`` down at the
centre of the objects' axis-aligned bounding box, with a vertical field of view
of ``50°`` at ``1200x896``. Its distance is the larger of the two distances at
which the scene's horizontal extent and its tilt-aware vertical extent each fill
``0.425`` of the image width / height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..geometry.camera import Camera, intrinsics_from_fovy
from ..geometry.se3 import inv_T, make_T
from .scene import SceneLayout


@dataclass(frozen=True)
class ViewSettings:
    """Settings of the default view.

    Attributes:
        yaw_deg: heading of the viewing direction about world z [deg]; 180 looks along -x.
        pitch_deg: downward tilt of the viewing direction [deg].
        fovy_deg: vertical field of view [deg] (MuJoCo's ``fovy``).
        width: image width [px].
        height: image height [px].
        fill: fraction of the image the scene's extents fill.
    """

    yaw_deg: float = 180.0
    pitch_deg: float = 45.0
    fovy_deg: float = 50.0
    width: int = 1200
    height: int = 896
    fill: float = 0.425

    def __post_init__(self):
        if not 0.0 < self.fovy_deg < 180.0:
            raise ValueError(f"fovy_deg must be in (0, 180), got {self.fovy_deg}")
        if not -90.0 < self.pitch_deg < 90.0:
            raise ValueError(f"pitch_deg must be in (-90, 90), got {self.pitch_deg}")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"width and height must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fill <= 1.0:
            raise ValueError(f"fill must be in (0, 1], got {self.fill}")


def view_axes(yaw_deg: float, pitch_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World directions of the camera's right, down and forward axes (OpenCV) ``(3,)`` each."""
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    forward = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])  # forward x z_world, horizontal
    down = np.cross(forward, right)
    return right, down, forward


def fit_distance(aabb: np.ndarray, settings: ViewSettings = ViewSettings()) -> float:
    """Camera-to-centre distance [m] at which the AABB ``(2, 3)`` fills ``settings.fill``.

    The horizontal extent is the box's width across the viewing direction; the
    tilt-aware vertical extent is its height and its depth along the (horizontal)
    viewing direction, both projected onto the tilted image plane's vertical axis.
    """
    aabb = np.asarray(aabb, dtype=float)
    if aabb.shape != (2, 3) or np.any(aabb[1] < aabb[0]):
        raise ValueError(f"aabb must be (2, 3) [min, max], got {aabb.tolist()}")
    sx, sy, sz = aabb[1] - aabb[0]
    yaw, pitch = np.radians(settings.yaw_deg), np.radians(settings.pitch_deg)
    across = abs(sx * np.sin(yaw)) + abs(sy * np.cos(yaw))
    along = abs(sx * np.cos(yaw)) + abs(sy * np.sin(yaw))
    horizontal = across
    vertical = sz * np.cos(pitch) + along * abs(np.sin(pitch))
    if max(horizontal, vertical) <= 0.0:
        raise ValueError("aabb: the scene has zero extent; nothing to frame")
    tan_y = np.tan(np.radians(settings.fovy_deg) / 2.0)
    tan_x = tan_y * settings.width / settings.height
    d_h = horizontal / (2.0 * settings.fill * tan_x)
    d_v = vertical / (2.0 * settings.fill * tan_y)
    return float(max(d_h, d_v))


def select_view(aabb: np.ndarray, settings: ViewSettings = ViewSettings()) -> Camera:
    """The default camera for a scene whose objects span ``aabb`` ``(2, 3)`` [m].

    Returns:
        ``Camera`` looking at the AABB centre from ``fit_distance`` along the
        settings' yaw and pitch, with ``K`` from ``fovy_deg`` and the image size.
    """
    aabb = np.asarray(aabb, dtype=float)
    d = fit_distance(aabb, settings)
    center = aabb.mean(axis=0)
    right, down, forward = view_axes(settings.yaw_deg, settings.pitch_deg)
    T_wc = make_T(np.stack([right, down, forward], axis=1), center - d * forward)
    K = intrinsics_from_fovy(settings.fovy_deg, settings.width, settings.height)
    return Camera(K=K, T_cw=inv_T(T_wc), width=settings.width, height=settings.height)


def objects_aabb(layout: SceneLayout, names: list[str] | None = None) -> np.ndarray:
    """World AABB ``(2, 3)`` [m] of the visual meshes of the layout's objects (not the table or wall)."""
    objs = [o for o in layout.objects if names is None or o.name in names]
    if not objs:
        raise ValueError(f"objects: no objects to bound (asked for {names})")
    pts = [trimesh.transform_points(o.asset.mesh.vertices, o.T_wo) for o in objs]
    allp = np.concatenate(pts, axis=0)
    return np.stack([allp.min(axis=0), allp.max(axis=0)])
