"""Depth-geometric pose hypotheses: ICP from a grid of rotations, scored by depth and silhouette.

This needs no texture, so it serves plain-coloured and thin targets where image features fail.
"""

from __future__ import annotations

import cv2
import numpy as np

from ...assets.asset import Asset
from ...geometry.camera import Camera
from ...geometry.hopf import hopf_grid
from ...geometry.se3 import make_T, transform_points
from ..search_pool import SceneMap, scene_map
from .cloud import o3d_cloud, unoccluded_points, visible_points
from .config import PoseConfig
from .hypothesis import Hypothesis
from .registration import icp_to
from .state import PoseSearchInputs, PoseSearchState

_DEFAULT_CONFIG = PoseConfig()  # frozen: one instance serves every call


def silhouette_iou(points_o: np.ndarray, T_wo: np.ndarray, camera: Camera, mask: np.ndarray,
                   scene_depth: np.ndarray | None = None, radius_px: int = 1, tolerance: float = 0.01) -> float:
    """IoU of the posed object's projected silhouette with ``mask``, aware of occlusion.

    The silhouette is the dense surface samples projected into the image and dilated by
    ``radius_px``. A silhouette pixel outside the mask counts against the pose only if a
    surface point there lies in front of the static scene (``scene_depth`` minus
    ``tolerance``): behind the anchor the target may be hidden, in front of it it would be seen.

    Args:
        points_o: ``(N, 3)`` dense surface points in the object frame [m].
        T_wo: ``(4, 4)`` pose.
        camera: the goal view.
        mask: ``(H, W)`` bool target mask.
        scene_depth: ``(H, W)`` z-depth [m] of the scene without the target (``s0``), or ``None``
            (then every silhouette pixel counts).
        radius_px: splat radius [px].
        tolerance: depth margin [m] of the occlusion test.
    """
    H, W = mask.shape
    pc = transform_points(camera.T_cw @ T_wo, points_o)
    pc = pc[pc[:, 2] > 1e-3]
    uv = (camera.K @ (pc / pc[:, 2:3]).T).T[:, :2]
    ys, xs = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))  # the mask's rows and columns
    pad = 30 + radius_px
    y0, y1 = max(ys[0] - pad, 0), min(ys[-1] + pad + 1, H)
    x0, x1 = max(xs[0] - pad, 0), min(xs[-1] + pad + 1, W)
    c = np.round(uv[:, 0]).astype(int)
    r = np.round(uv[:, 1]).astype(int)
    inside = (c >= x0) & (c < x1) & (r >= y0) & (r < y1)
    outside = int(((~inside) & (c >= 0) & (c < W) & (r >= 0) & (r < H)).sum() > 0) * int((~inside).sum())
    c, r, z = c[inside], r[inside], pc[inside, 2]
    front = np.ones(len(z), bool) if scene_depth is None else z < scene_depth[r, c] - tolerance
    k = np.ones((2 * radius_px + 1,) * 2, np.uint8)
    sil = np.zeros((y1 - y0, x1 - x0), np.uint8)
    sil[r - y0, c - x0] = 1
    seen = np.zeros_like(sil)
    seen[r[front] - y0, c[front] - x0] = 1
    sil = cv2.dilate(sil, k).astype(bool)
    seen = cv2.dilate(seen, k).astype(bool)
    m = mask[y0:y1, x0:x1]
    inter = int((sil & m).sum())
    union = int(m.sum()) + int((seen & ~m).sum()) + outside
    return inter / union if union else 0.0


def geometric_hypotheses(
    cloud_w: np.ndarray,
    mask: np.ndarray,
    camera: Camera,
    asset: Asset,
    config: PoseConfig = _DEFAULT_CONFIG,
    scene_depth: np.ndarray | None = None,
    seed: int = 0,
    initial: list[np.ndarray] | None = None,
) -> list[Hypothesis]:
    """Depth-geometric pose hypotheses: ICP from every Hopf rotation, scored by depth and silhouette.

    For each rotation of a Hopf grid (``geometric.n_sphere`` x ``geometric.n_inplane``, as
    object-to-camera rotations like the templates') the object's camera-facing points are centred
    on the goal cloud and registered with point-to-point ICP (Open3D) at the ``geometric.icp_scales``
    correspondence distances in turn; each result is
    scored by ``f_model · f_goal · exp(-rmse / d) · (1 + w · IoU_silhouette)``
    where ``f_model`` and ``f_goal`` are the fractions of visible model and goal points
    with a partner within ``d`` (half the ICP distance).

    Args:
        cloud_w: ``(N, 3)`` goal cloud in the world [m].
        mask: ``(H, W)`` bool target mask.
        camera: the goal view.
        asset: the target asset.
        config: settings (``geometric``, ``icp_distance``).
        scene_depth: ``(H, W)`` z-depth [m] of the scene without the target (occlusion-aware silhouette).
        seed: surface sampling seed.
        initial: extra ``(4, 4)`` initial poses (e.g. from image features) refined and scored alike.

    Returns:
        The hypotheses best first, each with its ``start`` (indices past the grid are the ``initial`` poses),
        ``rmse``, ``fitness`` (of the model points) and ``silhouette``.
    """
    inputs = PoseSearchInputs(cloud_w, mask, camera, asset, config, scene_depth, seed)
    with scene_map(inputs, config.processes) as pmap:
        return geometric_search(pmap, initial)


def geometric_search(pmap: SceneMap[PoseSearchState], initial: list[np.ndarray] | None) -> list[Hypothesis]:
    """``geometric_hypotheses`` on an opened scene: the ICP starts mapped over its processes."""
    geo = pmap.state.config.geometric
    starts = [(i, "grid", R_co) for i, R_co in enumerate(hopf_grid(geo.n_sphere, geo.n_inplane))]
    starts += [(len(starts) + i, "initial", T0) for i, T0 in enumerate(initial or [])]
    coarse = pmap.map(_geo_run, starts)
    coarse.sort(key=lambda h: -h.score)
    return coarse


def _geo_run(st: PoseSearchState, start: tuple[int, str, np.ndarray]) -> Hypothesis:
    """One ICP start of the geometric search, registered and scored (``geometric_hypotheses``)."""
    config, camera, scene_depth, pts = st.config, st.camera, st.scene_depth, st.pts
    geo = config.geometric
    index, kind, X = start
    if kind == "grid":
        # The rotation's camera-facing points centred on the goal cloud.
        R_wo = camera.T_wc[:3, :3] @ X
        T = make_T(R_wo, np.zeros(3))
        vis = unoccluded_points(pts, make_T(R_wo, st.centroid), camera, scene_depth)
        if len(vis) < 10:
            vis = visible_points(pts, make_T(R_wo, st.centroid), camera.T_wc[:3, 3])
        T[:3, 3] = st.centroid - R_wo @ vis.mean(axis=0)
    else:
        T = X
    for dist, iters in ((f * config.icp_distance, geo.icp_iters) for f in geo.icp_scales):
        vis = unoccluded_points(pts, T, camera, scene_depth)
        if len(vis) < 10:
            return Hypothesis(T, 0.0, np.inf, 0.0, 0.0, index)
        T = icp_to(vis, st.tgt, T, dist, iters)
    vis_w = transform_points(T, unoccluded_points(pts, T, camera, scene_depth))
    if len(vis_w) < 10:
        return Hypothesis(T, 0.0, np.inf, 0.0, 0.0, index)
    d_in = 0.5 * config.icp_distance
    d_model = st.tree.query(vis_w)[0]
    d_goal = np.asarray(st.tgt.compute_point_cloud_distance(o3d_cloud(vis_w)))
    f_m, f_g = float((d_model < d_in).mean()), float((d_goal < d_in).mean())
    rmse = float(np.sqrt(np.mean(np.minimum(d_model, 3 * d_in) ** 2)))
    iou = silhouette_iou(st.dense, T, camera, st.mask, scene_depth)
    score = f_m * f_g * np.exp(-rmse / d_in) * (1.0 + geo.silhouette_weight * iou)
    return Hypothesis(T, float(score), rmse, f_m, iou, index)
