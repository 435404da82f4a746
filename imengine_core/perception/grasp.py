"""Grasp perception composed: hand mask, depth alignment on the visible object, hand grounding.

``perceive_grasp`` reads pixels (edited image, ``s0``), the simulator's render of
``s0`` (object mask, depth, camera), the object's asset and pose, and the two
estimators. The alignment region is the object's rendered mask minus the hand
(``visible_anchor_mask``, shared with the goal pipeline): for grasping the anchor
is the object itself. The aligned depth under the hand mask, back-projected,
is the hand cloud that ``refine_hand`` grounds the hand estimate on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..assets.asset import Asset
from ..assets import hand as H
from ..geometry.camera import backproject_world
from ..geometry.se3 import transform_points
from .alignment import AlignmentResult, align_depth, visible_anchor_mask
from .hand import HandEstimate, HandEstimator
from .hand_mask import HandMaskConfig, hand_mask
from .hand_refine import ObjectSDF, RefineConfig, RefineResult, initial_translation, refine_hand


@dataclass
class GraspPerception:
    """What perception recovered from a grasp edit.

    Attributes:
        hand_mask: ``(H, W)`` bool.
        object_mask: ``(H, W)`` bool, the visible object (rendered mask minus the hand).
        alignment: depth alignment on ``object_mask``.
        hand_cloud_w: ``(N, 3)`` aligned world-frame hand points [m].
        estimate: the hand estimator's output (camera frame).
        refine: the grounding ``T_Δ`` and its losses.
        joints_w: ``(21, 3)`` refined joints [m].
        vertices_w: ``(V, 3)`` refined surface vertices [m].
        model_w: the refined hand as a model in the world (capsules for metrics).
        hoi: HOI metrics of the refined hand (dict), filled by the caller's evaluation.
    """

    hand_mask: np.ndarray
    object_mask: np.ndarray
    alignment: AlignmentResult
    hand_cloud_w: np.ndarray
    estimate: HandEstimate
    refine: RefineResult
    joints_w: np.ndarray
    vertices_w: np.ndarray
    model_w: H.HandModel
    hoi: dict


def visible_vertices(estimate: HandEstimate, mask: np.ndarray, K: np.ndarray, cell_px: int = 4,
                     depth_tol: float = 0.01) -> np.ndarray:
    """``(V,)`` bool: estimate vertices in front in their ``cell_px`` cell (a coarse z-buffer) inside ``mask``."""
    v = estimate.vertices_c
    uv = (v @ K.T)[:, :2] / v[:, 2:3]
    h, w = mask.shape
    ij = np.floor(uv / cell_px).astype(int)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    key = ij[:, 1] * (w // cell_px + 1) + ij[:, 0]
    zmin = np.full(key.max() + 1 if len(key) else 1, np.inf)
    np.minimum.at(zmin, key[ok], v[ok, 2])
    front = ok & (v[:, 2] <= zmin[key.clip(0)] + depth_tol)
    px = np.clip(uv.astype(int), 0, [w - 1, h - 1])
    return front & mask[px[:, 1], px[:, 0]]


def perceive_grasp(
    edited_image: np.ndarray,
    sidecar: dict,
    s0,
    object_asset: Asset,
    T_wo: np.ndarray,
    hand_estimator: HandEstimator,
    depth_estimator,
    object_name: str = "object",
    rng: np.random.Generator | None = None,
    mask_config: HandMaskConfig = HandMaskConfig(),
    refine_config: RefineConfig = RefineConfig(),
    sdf: ObjectSDF | None = None,
) -> GraspPerception:
    """Recovers the depicted hand in the world frame.

    Args:
        edited_image: ``(H, W, 3) uint8`` edited image.
        sidecar: the editor's sidecar (only simulated depth reads it).
        s0: ``RenderedScene`` of the original scene.
        object_asset: the object; ``T_wo`` its (simulator) pose.
        hand_estimator: HaMeR or its simulated stand-in.
        depth_estimator: a ``DepthEstimator``.
        rng: randomness of the estimators.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    cam = s0.camera
    hm = hand_mask(edited_image, s0.rgb, mask_config)
    obj_mask = visible_anchor_mask(s0.mask(object_name), hm)
    d_mono = depth_estimator.estimate(edited_image, sidecar, rng)
    al = align_depth(d_mono, s0.depth, obj_mask)
    d = al.apply(d_mono)
    cloud = backproject_world(d, cam, hm & np.isfinite(d) & (d > 0))
    est = hand_estimator.estimate(edited_image, hm, cam, rng)
    vis = visible_vertices(est, hm, cam.K)
    sdf = sdf or ObjectSDF(object_asset, T_wo)
    T_init = initial_translation(est.vertices_c[vis], cloud, cam.T_wc)
    tips = est.labels > 0  # finger vertices may touch; the palm centre rarely does in these grasps
    res = refine_hand(est.vertices_c[vis], est.vertices_c, cloud, sdf, T_init, refine_config, tips)
    model_w = H.HandModel(est.theta, res.T_delta @ est.T_ch)
    return GraspPerception(hm, obj_mask, al, cloud, est, res, transform_points(res.T_delta, est.joints_c),
                           transform_points(res.T_delta, est.vertices_c), model_w, {})
