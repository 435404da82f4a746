"""The anchor verdict of the smooth-field alignment (``judge_anchor``): silhouette-blurred
thin anchors, foreground pixels the target mask missed, and anchors that moved."""

import cv2
import numpy as np
import pytest

from imengine_core.geometry.se3 import make_T, rot_z
from imengine_core.perception.alignment import (
    align_depth_field,
    judge_anchor,
    silhouette_blurred_depth,
    visible_anchor_mask,
)
from imengine_core.perception.depth import bleed_edges
from imengine_core.perception.segmentation import change_mask
from imengine_core.simulated.depth import SimulatedDepth

H, W = 120, 160


def _bars_scene(n_bars: int = 6, bar_px: int = 3, bar_depth: float = 0.60, back_depth: float = 0.75):
    """Depth ``(H, W)`` of thin horizontal bars in front of a back plane, and the bars' mask."""
    d = np.full((H, W), back_depth, np.float32)
    mask = np.zeros((H, W), bool)
    for k in range(n_bars):
        y = 10 + k * 18
        mask[y:y + bar_px, 20:140] = True
    d[mask] = bar_depth
    return d, mask


def _noisy(d: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    return d + np.random.default_rng(seed).normal(0.0, sigma, d.shape).astype(np.float32)


def test_blurred_depth_of_crop_equals_full_image():
    d, mask = _bars_scene()
    small = np.zeros_like(mask)
    small[28:31, 40:60] = True
    full = bleed_edges(d, 3, 0.02)
    crop = silhouette_blurred_depth(d, small, 3, 0.02)
    assert np.allclose(crop[small], full[small], atol=1e-6)
    assert np.abs(full[small] - d[small]).max() > 0.02  # the blur is visible on a 3 px bar


def test_thin_anchor_blurred_by_the_depth_model_is_unchanged():
    d, mask = _bars_scene()
    seen = bleed_edges(_noisy(d, 0.002, 0), 3, 0.02)  # what monocular depth makes of thin bars
    v = judge_anchor(seen, d, mask, min_inlier_ratio=0.9)
    assert v.accepted and v.inlier_ratio > 0.97, v
    sharp_only = judge_anchor(seen, d, mask, min_inlier_ratio=0.9, blur_px=0)
    assert not sharp_only.accepted and sharp_only.inlier_ratio < 0.9, sharp_only


def test_moved_thin_anchor_is_changed():
    d, mask = _bars_scene()
    moved, _ = _bars_scene()
    moved = np.roll(moved, 7, axis=0)  # the bars slid 7 px: the back plane shows where they were
    v = judge_anchor(bleed_edges(_noisy(moved, 0.002, 1), 3, 0.02), d, mask, min_inlier_ratio=0.9)
    assert not v.accepted and v.reason == "anchor_changed" and v.vanished_ratio > 0.5, v


def _plane_anchor():
    d = np.full((H, W), 0.8, np.float32)
    mask = np.zeros((H, W), bool)
    mask[20:100, 20:140] = True
    d[mask] = 0.6
    return d, mask


def test_foreground_in_front_of_the_anchor_is_occlusion_not_change():
    d, mask = _plane_anchor()
    seen = _noisy(d, 0.002, 2)
    seen[30:50, 30:102] = 0.45  # 15 cm in front: part of the target its mask missed (15 % of the anchor)
    v = judge_anchor(seen, d, mask, min_inlier_ratio=0.9)
    assert v.accepted and 0.12 < v.occluded_ratio < 0.18 and v.n_judged < v.n_pixels, v
    seen[20:70, 20:140] = 0.45  # most of the anchor hidden: no verdict on what is left
    v = judge_anchor(seen, d, mask, min_inlier_ratio=0.9)
    assert not v.accepted and v.occluded_ratio > 0.3, v


def test_anchor_seen_behind_its_render_is_changed_even_with_many_inliers():
    d, mask = _plane_anchor()
    seen = _noisy(d, 0.002, 3)
    seen[20:26, 20:140] = 0.8  # the anchor's top rows show the background behind it (7.5 % of it)
    v = judge_anchor(seen, d, mask, min_inlier_ratio=0.9)
    assert v.inlier_ratio > 0.9 and 0.05 < v.vanished_ratio < 0.1
    assert not v.accepted and v.reason == "anchor_changed", v
    assert judge_anchor(seen, d, mask, min_inlier_ratio=0.9, max_vanished_ratio=0.1).accepted


def test_judge_anchor_input_checks():
    d, mask = _plane_anchor()
    with pytest.raises(ValueError, match="shapes"):
        judge_anchor(d[:, :-1], d, mask)
    v = judge_anchor(d, d, np.zeros_like(mask))
    assert not v.accepted and v.reason == "anchor_not_visible"


# ----------------------------------------------------------------------------- rendered scene

# The mug hangs in front of the post's block, covering about a third of the post.
T_WO_FRONT = make_T(rot_z(2.1), [0.09, 0.0, 0.12])


@pytest.fixture(scope="module")
def front_scene(cache_dir):
    from .conftest import make_goal_scene

    return make_goal_scene(cache_dir, T_wo_goal=T_WO_FRONT)


def _top_half(mask: np.ndarray) -> np.ndarray:
    """A segmentation that found only the upper half of the target."""
    ys, _ = np.nonzero(mask)
    return mask & (np.arange(mask.shape[0]) < ys.mean())[:, None]


def _static(moved_rgb, g, target_mask):
    ch = change_mask(moved_rgb, g.s0.rgb) | g.s0.mask("target") | target_mask
    return ~cv2.dilate(ch.astype(np.uint8), np.ones((13, 13), np.uint8)).astype(bool)


def test_field_verdict_tolerates_a_target_mask_missing_half_the_target(front_scene):
    g = front_scene
    tm = g.goal.mask("target")
    partial = _top_half(tm)
    om = visible_anchor_mask(g.s0.mask("anchor"), partial)
    assert (om & tm).sum() > 0.15 * om.sum()  # the missed target pixels cover the anchor
    dm = SimulatedDepth().estimate(g.goal.rgb, {"depth": g.goal.depth}, np.random.default_rng(0))
    res = align_depth_field(dm, g.s0.depth, _static(g.goal.rgb, g, partial), om, min_inlier_ratio=0.9)
    assert res.accepted and res.inlier_ratio > 0.95 and 0.15 < res.occluded_ratio < 0.3, res
    assert res.vanished_ratio < 0.01


@pytest.mark.parametrize("shift", [[0.0, 0.04, 0.0], [0.03, 0.0, 0.0], [0.0, 0.0, 0.02]])
@pytest.mark.parametrize("half_mask", [False, True])
def test_field_verdict_flags_moved_anchor(front_scene, shift, half_mask):
    from .conftest import T_WA, layout_for, render_layout

    g = front_scene
    moved = render_layout(layout_for(g.target, g.anchor, g.T_wo_goal, T_wa=make_T(t=shift) @ T_WA), g.camera)
    dm = SimulatedDepth().estimate(moved.rgb, {"depth": moved.depth}, np.random.default_rng(0))
    fg = _top_half(moved.mask("target")) if half_mask else moved.mask("target")
    om = visible_anchor_mask(g.s0.mask("anchor"), fg)
    res = align_depth_field(dm, g.s0.depth, _static(moved.rgb, g, fg), om, min_inlier_ratio=0.9)
    assert not res.accepted and res.reason == "anchor_changed", res
