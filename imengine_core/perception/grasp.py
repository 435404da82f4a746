"""Grasp perception composed: hand mask, depth alignment on the visible object, hand grounding.

``perceive_grasp`` reads pixels (edited image, ``s0``), the simulator's render of
``s0`` (object mask, depth, camera), the object's asset and pose, and the two
estimators. The alignment region is the object's rendered mask minus the hand
(``visible_anchor_mask``, shared with the goal pipeline): for grasping the anchor
is the object itself. The aligned depth under the hand mask, back-projected,
is the hand cloud that ``refine_hand`` grounds the hand estimate on.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..assets import hand as H
from ..assets.asset import Asset
from ..geometry.camera import backproject_world
from ..geometry.se3 import make_T, transform_points
from .alignment import AlignmentResult, align_depth, visible_anchor_mask
from .hand import HandEstimate, HandEstimator
from .hand_mask import HandMaskConfig, hand_mask, in_front_mask
from .hand_refine import ObjectSDF, RefineConfig, RefineResult, initial_translation, refine_hand

# Shared default settings (frozen dataclasses, so one instance serves every call).
_DEFAULT_MASK_CONFIG = HandMaskConfig()
_DEFAULT_REFINE_CONFIG = RefineConfig()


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


@dataclass(frozen=True)
class GroundingStarts:
    """Multi-start schedule of the hand grounding (``ground_hand``).

    Attributes:
        depth_offsets: offsets [m] of the estimate's visible-surface median depth from the
            hand cloud's median depth, one start each (weak-perspective: HaMeR's metric depth
            is unknown, its image position is not).
        roll_deg: rotations [deg] about the camera's optical axis through the visible
            vertices' centroid, crossed with ``depth_offsets``.
        screen_iters: Chamfer-only L-BFGS steps that rank the starts.
        screen_points: cloud / vertex subsample of the ranking runs.
        finalists: best-ranked starts refined with the full objective; the least total loss wins.
        final_chamfer_iters: Chamfer-only steps before the full objective on a finalist (it
            starts from its ranking run's fit).
        final_points: cloud / vertex subsample of the finalists' runs.
    """

    depth_offsets: tuple = (-0.02, 0.0, 0.02)
    roll_deg: tuple = (-15.0, 0.0, 15.0)
    screen_iters: int = 12
    screen_points: int = 400
    finalists: int = 2
    final_chamfer_iters: int = 10
    final_points: int = 1200


def _slid(est: HandEstimate, factor: float) -> HandEstimate:
    """The estimate moved along its root's viewing ray, the root's depth times ``factor``."""
    d = est.joints_c.mean(axis=0) * (factor - 1.0)
    T = est.T_ch.copy()
    T[:3, 3] += d
    return HandEstimate(est.joints_c + d, est.vertices_c + d, est.labels, est.theta, T)


def ground_hand(est: HandEstimate, hand_mask_: np.ndarray, cloud_w: np.ndarray, camera, sdf: ObjectSDF,
                config: RefineConfig = _DEFAULT_REFINE_CONFIG, starts: GroundingStarts = GroundingStarts()
                ) -> RefineResult:
    """``T_Δ`` (estimate camera frame → world) from several starts, the least full loss winning.

    Each start slides the estimate along its root ray so that the median depth of its visible
    vertices is the hand cloud's median depth plus an offset (``starts.depth_offsets``), then
    recomputes which vertices are visible at that placement (the projected size changes with
    depth), rolls it about the optical axis (``starts.roll_deg``) and centres it on the cloud's
    median (``initial_translation``). A short Chamfer-only refinement ranks the starts; the
    best ``starts.finalists`` get the full objective (``refine_hand``) and the one of least
    total loss is returned, its ``T_delta`` composed back onto the unslid estimate.
    """
    cloud_c = transform_points(camera.T_cw, cloud_w)
    z_cloud = float(np.median(cloud_c[:, 2]))
    vis0 = visible_vertices(est, hand_mask_, camera.K)
    z_est = float(np.median(est.vertices_c[vis0 if vis0.sum() >= 20 else slice(None), 2]))
    screen = dataclasses.replace(config, chamfer_iters=starts.screen_iters, max_points=starts.screen_points)
    ranked = []
    for dz in starts.depth_offsets:
        e = _slid(est, (z_cloud + dz) / z_est)
        vis = visible_vertices(e, hand_mask_, camera.K)
        if vis.sum() < 20:
            continue
        c = e.vertices_c[vis].mean(axis=0)
        for roll in starts.roll_deg:
            R = Rotation.from_rotvec(np.radians(roll) * np.array([0.0, 0.0, 1.0])).as_matrix()
            T_init = initial_translation(e.vertices_c[vis], cloud_w, camera.T_wc @ make_T(R, c - R @ c))
            r = refine_hand(e.vertices_c[vis], e.vertices_c, cloud_w, None, T_init, screen)
            ranked.append((r.losses["total"], e, vis, r.T_delta))
    if not ranked:
        raise ValueError("hand_mask: fewer than 20 estimate vertices fall inside it at any start depth")
    ranked.sort(key=lambda x: x[0])
    final = dataclasses.replace(config, chamfer_iters=starts.final_chamfer_iters, max_points=starts.final_points)
    best = None
    for _, e, vis, T_d in ranked[: starts.finalists]:
        r = refine_hand(e.vertices_c[vis], e.vertices_c, cloud_w, sdf, T_d, final, e.labels > 0)
        r.T_delta = r.T_delta @ make_T(np.eye(3), e.joints_c[0] - est.joints_c[0])
        if best is None or r.losses["total"] < best.losses["total"]:
            best = r
    assert best is not None  # ``ranked`` is not empty and ``starts.finalists`` >= 1
    return best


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
    mask_config: HandMaskConfig = _DEFAULT_MASK_CONFIG,
    refine_config: RefineConfig = _DEFAULT_REFINE_CONFIG,
    sdf: ObjectSDF | None = None,
    starts: GroundingStarts = GroundingStarts(),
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
        starts: multi-start schedule of the grounding (``ground_hand``).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    cam = s0.camera
    d_mono = depth_estimator.estimate(edited_image, sidecar, rng)
    # Two passes: the first mask gives the object pixels to align on; the aligned depth then tells
    # dark skin in front of the table from a shadow on it, and the final mask is aligned on again.
    hm = hand_mask(edited_image, s0.rgb, mask_config)
    al = align_depth(d_mono, s0.depth, visible_anchor_mask(s0.mask(object_name), hm))
    hm = hand_mask(edited_image, s0.rgb, mask_config, in_front=in_front_mask(al.apply(d_mono), s0.depth, mask_config))
    obj_mask = visible_anchor_mask(s0.mask(object_name), hm)
    al = align_depth(d_mono, s0.depth, obj_mask)
    d = al.apply(d_mono)
    cloud = backproject_world(d, cam, hm & np.isfinite(d) & (d > 0))
    est = hand_estimator.estimate(edited_image, hm, cam, rng)
    sdf = sdf or ObjectSDF(object_asset, T_wo)
    # Finger vertices may touch (``refine_hand``'s contact set); the palm centre rarely does.
    res = ground_hand(est, hm, cloud, cam, sdf, refine_config, starts)
    model_w = H.HandModel(est.theta, res.T_delta @ est.T_ch)
    return GraspPerception(hm, obj_mask, al, cloud, est, res, transform_points(res.T_delta, est.joints_c),
                           transform_points(res.T_delta, est.vertices_c), model_w, {})
