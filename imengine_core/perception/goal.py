"""Goal perception: from an edited goal image back to the target's world pose.

The steps of the paper's "Perception" section, in order: segment the moved
target (pixels only), estimate monocular depth of the edited image, align it to
the renderer's depth on the visible anchor (rejecting the scene when the
anchor changed), and estimate the 6-DoF pose with templates, correspondences,
Kabsch and ICP. Ground truth never enters: inputs are the edited image (and,
for simulated depth only, its backend sidecar), the original render, and the
target asset.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from ..assets.asset import Asset
from ..blas import blas_threads
from ..errors import EditRejected
from ..geometry.hopf import hopf_grid
from ..sim.render import RenderedScene
from .alignment import AlignmentResult, FieldAlignmentResult, align_depth, align_depth_field, visible_anchor_mask
from .depth import DepthEstimator
from .pose import PoseConfig, PoseResult, estimate_pose, render_templates
from .search_pool import start_helpers
from .segmentation import AppearanceModel, SegmentationConfig, change_mask, segment_target_classic


class PerceptionRejected(EditRejected):
    """Perception refuses the edit (``reason``: ``anchor_changed``, ``anchor_not_visible``, ``no_target``…)."""

    def __init__(self, reason: str, message: str):
        self.reason = reason
        super().__init__(f"{reason}: {message}")


@dataclass(frozen=True)
class GoalPerceptionConfig:
    """Settings of goal perception.

    Attributes:
        alignment: ``field`` (default: smooth scale field fitted on the unchanged scene,
            anchor judged on its residuals), or an affine fit on the anchor: ``ransac``, ``huber``, ``lstsq``.
        field_cells: control-grid cells of the ``field`` alignment.
        field_stride: the ``field`` alignment fits every ``field_stride``-th pixel per direction.
        field_min_inlier_ratio: anchor inlier ratio below which ``field`` judges the anchor changed.
        static_margin_px: changed pixels are grown by this margin [px] before the static region is taken.
        pose: pose-estimator settings.
        segmentation: classic segmentation thresholds.
        appearance_templates: templates (of the 48) used for the colour model.
        blas_threads: OpenBLAS threads while perceiving (``blas_threads``).
    """

    alignment: Literal["field", "ransac", "huber", "lstsq"] = "field"
    field_cells: int = 5
    field_stride: int = 8
    field_min_inlier_ratio: float = 0.9
    static_margin_px: int = 6
    pose: PoseConfig = field(default_factory=PoseConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    appearance_templates: int = 12
    blas_threads: int = 1


@dataclass
class GoalPerception:
    """What perception recovered.

    Attributes:
        mask: ``(H, W)`` bool target mask in the edited image.
        depth_mono: ``(H, W)`` monocular depth [affine-ambiguous].
        depth_aligned: ``(H, W)`` metric depth [m].
        alignment: the anchor alignment fit and verdict.
        pose: the pose hypotheses (best first).
        cloud_w: ``(N, 3)`` DBSCAN-cleaned goal cloud in the world [m].
        timings: seconds per step (``pose_*``: the pose estimator's steps, part of ``pose``).
    """

    mask: np.ndarray
    depth_mono: np.ndarray
    depth_aligned: np.ndarray
    alignment: AlignmentResult | FieldAlignmentResult
    pose: PoseResult
    cloud_w: np.ndarray
    timings: dict[str, float]

    @property
    def T_wo(self) -> np.ndarray:
        return self.pose.best.T_wo


def target_appearance(s0: RenderedScene, target: Asset, config: GoalPerceptionConfig = GoalPerceptionConfig(),
                      target_name: str = "target") -> AppearanceModel:
    """Colour model of the target from a spread of its rendered templates against the ``s0`` background."""
    cam = s0.camera
    dist = float(np.median(s0.depth[s0.mask(target_name)])) if s0.mask(target_name).any() else 0.6
    rotations = hopf_grid(config.pose.templates.n_sphere, config.pose.templates.n_inplane)
    step = max(1, len(rotations) // config.appearance_templates)
    tpls = render_templates(target, float(cam.K[0, 0]), dist, rotations[::step], R_wc=cam.T_wc[:3, :3])
    return AppearanceModel([x.rgb for x in tpls], [x.mask for x in tpls], s0.rgb, ~s0.mask(target_name))


def segment_goal_target(edited_image: np.ndarray, s0: RenderedScene, target: Asset,
                        config: GoalPerceptionConfig = GoalPerceptionConfig(),
                        target_name: str = "target") -> np.ndarray:
    """``(H, W)`` bool mask of the moved target (classic segmenter, pixels only)."""
    appearance = target_appearance(s0, target, config, target_name)
    return segment_target_classic(edited_image, s0.rgb, s0.mask(target_name), appearance, config.segmentation)


def perceive_goal(
    edited_image: np.ndarray,
    sidecar: dict | None,
    s0: RenderedScene,
    target: Asset,
    depth: DepthEstimator,
    config: GoalPerceptionConfig = GoalPerceptionConfig(),
    seed: int = 0,
    target_name: str = "target",
    anchor_name: str = "anchor",
) -> GoalPerception:
    """Recovers the target's world pose from the edited goal image.

    Args:
        edited_image: ``(H, W, 3) uint8`` edited image (the render's resolution).
        sidecar: the editor's backend-private data; only a simulated depth backend reads it.
        s0: the original render (RGB, depth, segmentation, camera).
        target: the target asset (mesh in its object frame).
        depth: the monocular depth backend.
        config: settings.
        seed: randomness of the depth model and of RANSAC.

    Raises:
        PerceptionRejected: the anchor changed, is not visible, or no target was found.
    """
    # The pose searches' helper processes start now and import while the target is segmented.
    start_helpers(config.pose.processes)
    with blas_threads(config.blas_threads):
        return _perceive_goal(edited_image, sidecar, s0, target, depth, config, seed, target_name, anchor_name)


def _perceive_goal(edited_image: np.ndarray, sidecar: dict | None, s0: RenderedScene, target: Asset,
                   depth: DepthEstimator, config: GoalPerceptionConfig, seed: int, target_name: str,
                   anchor_name: str) -> GoalPerception:
    tim: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    cam = s0.camera
    t = time.perf_counter()
    mask = segment_goal_target(edited_image, s0, target, config, target_name)
    tim["segmentation"] = time.perf_counter() - t
    if mask.sum() < 30:
        raise PerceptionRejected(
            "no_target", f"the moved target was not found in the edited image ({int(mask.sum())} px)"
        )

    t = time.perf_counter()
    d_mono = depth.estimate(edited_image, sidecar, rng)
    tim["depth"] = time.perf_counter() - t

    t = time.perf_counter()
    omega = visible_anchor_mask(s0.mask(anchor_name), mask)
    al: AlignmentResult | FieldAlignmentResult
    if config.alignment == "field":
        # Everything the edit left unchanged is a depth reference (see align_depth_field).
        moved = change_mask(edited_image, s0.rgb, config.segmentation) | s0.mask(target_name) | mask
        k = np.ones((2 * config.static_margin_px + 1,) * 2, np.uint8)
        static = ~cv2.dilate(moved.astype(np.uint8), k).astype(bool)
        al = align_depth_field(d_mono, s0.depth, static, omega, cells=config.field_cells, stride=config.field_stride,
                               min_inlier_ratio=config.field_min_inlier_ratio)
    else:
        al = align_depth(d_mono, s0.depth, omega, method=config.alignment, seed=seed)
    tim["alignment"] = time.perf_counter() - t
    if not al.accepted:
        raise PerceptionRejected(
            al.reason or "anchor_changed",
            f"anchor depth alignment rejected (inlier ratio {al.inlier_ratio:.2f}, "
            f"residual {al.residual_rms * 1000:.1f} mm)",
        )
    d_aligned = al.apply(d_mono)

    t = time.perf_counter()
    pose = estimate_pose(edited_image, mask, d_aligned, cam, target, config.pose, seed=seed,
                         scene_depth=s0.depth, scene_rgb=s0.rgb)
    tim["pose"] = time.perf_counter() - t
    tim.update({f"pose_{k}": v for k, v in pose.timings.items() if k != "total"})
    tim["total"] = sum(v for k, v in tim.items() if not k.startswith("pose_"))
    assert pose.cloud_w is not None  # ``estimate_pose`` returns the goal cloud it fitted to
    return GoalPerception(mask, d_mono, d_aligned, al, pose, pose.cloud_w, tim)
