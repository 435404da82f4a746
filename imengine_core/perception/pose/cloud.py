"""Point clouds: the goal cloud the depth shows, and the model points the camera can see."""

from __future__ import annotations

import cv2
import numpy as np
import open3d as o3d

from ...errors import ImEngineError
from ...geometry.camera import Camera, backproject
from ...geometry.se3 import transform_points

o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)


def o3d_cloud(p: np.ndarray) -> o3d.geometry.PointCloud:
    """Open3D cloud of ``(N, 3)`` points (float64)."""
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(p, dtype=np.float64)))


def edge_free(depth: np.ndarray, mask: np.ndarray, thr: float) -> np.ndarray:
    """Pixels of ``mask`` with depth, off depth edges (within ``thr`` [m] of their 3x3 median)."""
    med = cv2.medianBlur(depth.astype(np.float32), 3)
    return mask & (depth > 0) & (np.abs(depth - med) < thr)


def goal_cloud(depth: np.ndarray, mask: np.ndarray, camera: Camera, eps: float, min_points: int,
               edge_threshold: float) -> np.ndarray:
    """World points ``(N, 3)`` of the mask through the aligned depth, largest DBSCAN cluster kept."""
    ok = edge_free(depth, mask, edge_threshold)
    p = transform_points(camera.T_wc, backproject(depth, camera.K, ok))
    if len(p) < min_points:
        raise ImEngineError("pose: the target mask has too few pixels with depth")
    labels = np.asarray(o3d_cloud(p).cluster_dbscan(eps=eps, min_points=min_points))
    if (labels >= 0).any():
        p = p[labels == np.bincount(labels[labels >= 0]).argmax()]
    return p


def visible_points(points_o: np.ndarray, T_wo: np.ndarray, camera_pos_w: np.ndarray) -> np.ndarray:
    """Object-frame points ``(N, 3)`` facing the camera under ``T_wo`` (Open3D hidden-point removal)."""
    pw = transform_points(T_wo, points_o)
    diam = float(np.linalg.norm(pw.max(0) - pw.min(0)))
    dist = float(np.linalg.norm(pw.mean(0) - camera_pos_w))
    _, idx = o3d_cloud(pw).hidden_point_removal(camera_pos_w.astype(float), 100.0 * max(diam, dist))
    return points_o[np.asarray(idx, dtype=int)]


def unoccluded_points(points_o: np.ndarray, T_wo: np.ndarray, camera: Camera, scene_depth: np.ndarray | None,
                      tolerance: float = 0.01) -> np.ndarray:
    """Object-frame points ``(N, 3)`` that face the camera and lie in front of the static scene.

    Hidden-point removal handles self-occlusion; a point that projects where the
    original render (``scene_depth``) has a surface nearer than the point by more than
    ``tolerance`` [m] is hidden by the scene (a bottle's body inside its rack cell) and has
    no partner in the goal cloud. Points outside the image are dropped.
    """
    vis = visible_points(points_o, T_wo, camera.T_wc[:3, 3])
    if scene_depth is None or len(vis) == 0:
        return vis
    pc = transform_points(camera.T_cw @ T_wo, vis)
    z = np.maximum(pc[:, 2], 1e-6)
    u = np.round(camera.K[0, 0] * pc[:, 0] / z + camera.K[0, 2]).astype(int)
    v = np.round(camera.K[1, 1] * pc[:, 1] / z + camera.K[1, 2]).astype(int)
    H, W = scene_depth.shape
    inside = (pc[:, 2] > 1e-3) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    keep = np.zeros(len(vis), bool)
    sd = scene_depth[v[inside], u[inside]]
    keep[inside] = (sd <= 0) | (pc[inside, 2] < sd + tolerance)
    return vis[keep]
