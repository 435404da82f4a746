"""Smooth-field depth alignment, the depth-geometric pose provider, shadow-aware change
detection and the symmetry-aware rotation metric."""

import cv2
import numpy as np
import pytest

from imengine_core.evaluation.goal_metrics import symmetric_rotation_error_deg
from imengine_core.geometry.se3 import make_T, rot_x, rot_z
from imengine_core.perception.alignment import align_depth_field, control_grid_field, visible_anchor_mask
from imengine_core.perception.pose import silhouette_iou
from imengine_core.perception.segmentation import SegmentationConfig, change_mask
from imengine_core.simulated.depth import SimulatedDepth


def _static(g):
    moved = g.s0.mask("target") | g.goal.mask("target")
    return ~cv2.dilate(moved.astype(np.uint8), np.ones((13, 13), np.uint8)).astype(bool)


def test_control_grid_field_is_bicubic_upsampling():
    c = np.random.default_rng(0).uniform(0.5, 1.5, 16)
    ref = cv2.resize(c.reshape(4, 4).astype(np.float32), (120, 90), interpolation=cv2.INTER_CUBIC)
    assert np.abs(control_grid_field((90, 120), 3, c) - ref).max() < 1e-5


def test_field_alignment_removes_warp_and_affine(goal_scene):
    g = goal_scene
    om = visible_anchor_mask(g.s0.mask("anchor"), g.goal.mask("target"))
    tm = g.goal.mask("target")
    for seed in range(2):
        dm = SimulatedDepth().estimate(g.goal.rgb, {"depth": g.goal.depth}, np.random.default_rng(seed))
        res = align_depth_field(dm, g.s0.depth, _static(g), om)
        assert res.accepted and res.inlier_ratio > 0.9, res
        err = res.apply(dm) - g.goal.depth
        assert abs(np.median(err[tm])) < 0.004  # target depth unbiased within 4 mm


@pytest.mark.parametrize("shift", [[0.0, 0.04, 0.0], [0.03, 0.0, 0.0]])
def test_field_alignment_flags_moved_anchor(goal_scene, shift):
    from .conftest import T_WA, layout_for, render_layout

    g = goal_scene
    moved = render_layout(layout_for(g.target, g.anchor, g.T_wo_goal, T_wa=make_T(t=shift) @ T_WA), g.camera)
    dm = SimulatedDepth().estimate(moved.rgb, {"depth": moved.depth}, np.random.default_rng(0))
    ch = change_mask(moved.rgb, g.s0.rgb) | g.s0.mask("target") | moved.mask("target")
    static = ~cv2.dilate(ch.astype(np.uint8), np.ones((13, 13), np.uint8)).astype(bool)
    res = align_depth_field(dm, g.s0.depth, static, visible_anchor_mask(g.s0.mask("anchor"), moved.mask("target")),
                            min_inlier_ratio=0.9)
    assert not res.accepted and res.reason == "anchor_changed", res


def test_silhouette_iou_prefers_true_pose(goal_scene):
    g = goal_scene
    pts = g.target.sample_surface(6000, seed=0)
    m = g.goal.mask("target")
    good = silhouette_iou(pts, g.T_wo_goal, g.camera, m, g.s0.depth)
    bad = silhouette_iou(pts, make_T(t=[0.0, 0.03, 0.0]) @ g.T_wo_goal, g.camera, m, g.s0.depth)
    assert good > 0.8 and bad < good - 0.2


def test_shadows_are_not_changes():
    rng = np.random.default_rng(0)
    s0 = rng.integers(90, 160, (120, 160, 3)).astype(np.uint8)
    s0 = cv2.GaussianBlur(s0, (0, 0), 2)
    ed = s0.copy()
    ed[20:60, 20:60] = (ed[20:60, 20:60] * 0.6).astype(np.uint8)  # a cast shadow
    ed[70:100, 100:104] = (250, 30, 30)  # a thin red object, 4 px wide
    cfg = SegmentationConfig()
    m = change_mask(ed, s0, cfg, drop_shadows=True)
    assert m[75:95, 101:103].all()  # the thin object survives (no morphological opening)
    assert m[25:55, 25:55].mean() < 0.05
    assert change_mask(ed, s0, cfg)[25:55, 25:55].mean() > 0.9


def test_symmetric_rotation_error():
    R = rot_x(0.3)[:3, :3] if np.asarray(rot_x(0.3)).shape == (4, 4) else rot_x(0.3)
    Rz = rot_z(1.2)[:3, :3] if np.asarray(rot_z(1.2)).shape == (4, 4) else rot_z(1.2)
    a = np.array([0.0, 0.0, 1.0])
    assert symmetric_rotation_error_deg(R, R @ Rz, a, 0) < 1e-4  # turn about the axis is free
    assert abs(symmetric_rotation_error_deg(R, R @ Rz, None) - np.degrees(1.2)) < 1e-6
    # 4-fold: a quarter turn is free, 1.2 rad leaves |1.2 - pi/2|.
    assert abs(symmetric_rotation_error_deg(R, R @ Rz, a, 4) - np.degrees(abs(1.2 - np.pi / 2))) < 1e-6
    tilt = rot_x(0.1)[:3, :3] if np.asarray(rot_x(0.1)).shape == (4, 4) else rot_x(0.1)
    assert abs(symmetric_rotation_error_deg(R, R @ tilt @ Rz, a, 0) - np.degrees(0.1)) < 1e-6


def test_geometric_provider_recovers_synthetic_pose(goal_scene):
    """Perfect depth: ICP from the Hopf grid, then render-and-compare (texture breaks the mug's flip symmetry)."""
    from imengine_core.geometry.se3 import pose_error
    from imengine_core.perception.pose import PoseConfig, estimate_pose

    g = goal_scene
    res = estimate_pose(g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.camera, g.target,
                        PoseConfig(provider="geometric"), scene_depth=g.s0.depth)
    dt, dr = pose_error(res.best.T_wo, g.T_wo_goal)
    assert res.best.provider == "render_compare"
    assert dt < 0.003 and dr < 2.0, (dt, dr)


def test_render_score_prefers_true_pose_over_flip(goal_scene):
    """The test mug's shape is symmetric under a half turn about its x axis through the centre; texture is not."""
    from imengine_core.perception.pose import HypothesisRenderer

    g = goal_scene
    flip = g.T_wo_goal @ make_T(rot_x(np.pi), [0.0, 0.0, 0.10])  # body spans z in [0, 0.10]
    with HypothesisRenderer(g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth) as hr:
        good, bad = hr.score(g.T_wo_goal), hr.score(flip)
        assert good.silhouette > 0.95 and good.depth > 0.95 and good.appearance > 0.9
        assert bad.silhouette > 0.85  # the geometry hardly tells them apart …
        assert good.total > bad.total + 0.3  # … the texture does
        T_off = make_T(t=[0.0, 0.0, 0.0])
        ray = g.T_wo_goal[:3, 3] - g.camera.T_wc[:3, 3]
        T_off[:3, 3] = 0.02 * ray / np.linalg.norm(ray)
        T_ref, _ = hr.refine_translation(T_off @ g.T_wo_goal)
        assert np.linalg.norm(T_ref[:3, 3] - g.T_wo_goal[:3, 3]) < 0.004


def test_turn_axes_flip_a_tube_about_its_middle(cache_dir):
    """A tube's origin is its bottom: the end-over-end flip must turn about an axis through its middle."""
    from imengine_core.assets.registry import build_asset
    from imengine_core.perception.pose import turn_axes

    tube = build_asset("test_tube", {}, cache_dir=cache_dir)
    L = float(tube.annotations.scalars["length"])
    c, a = turn_axes(tube)
    mid = [k for k in range(a.shape[1]) if abs(a[2, k]) < 0.1 and abs(c[2, k] - L / 2) < 0.2 * L]
    assert mid, (c, a)


def test_composite_cue_and_scene_priors(goal_scene):
    """The hypothesis rendered over s0 explains the edit at the true pose, not at a turned one;
    a pose inside the table, or one reaching out of the compared crop, loses its silhouette."""
    from imengine_core.perception.pose import HypothesisRenderer

    g = goal_scene
    turned = g.T_wo_goal @ make_T(rot_z(np.pi / 2))
    sunk = make_T(t=[0.0, 0.0, -0.2]) @ g.T_wo_goal  # the goal is 9 cm above the table top
    with HypothesisRenderer(g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth,
                            scene_rgb=g.s0.rgb) as hr:
        good, bad = hr.score(g.T_wo_goal), hr.score(turned)
        assert good.composite > 0.7 and good.composite > bad.composite + 0.2, (good, bad)
        assert hr.below_floor_fraction(g.T_wo_goal) == 0.0 and hr.below_floor_fraction(sunk) > 0.5
        assert hr.outside_fraction(g.T_wo_goal) == 0.0
        far = make_T(t=[0.0, 0.4, 0.0]) @ g.T_wo_goal  # well beyond the crop, in plain view
        assert hr.outside_fraction(far) > 0.9 and hr.score(far).silhouette == 0.0
        hr.set_resolution(96)
        assert max(hr.camera.width, hr.camera.height) <= 96 and hr.mask.shape == (hr.camera.height, hr.camera.width)
        assert hr.score(g.T_wo_goal).total > hr.score(turned).total


def test_centre_on_mask_removes_image_plane_offset(goal_scene):
    """A pose off by 8 mm across the view and 1 cm along it is brought back onto the viewing ray of
    the true pose (where its silhouette covers the observed mask), moving parallel to the image
    plane only; a turned pose gains score by it."""
    from imengine_core.perception.pose import HypothesisRenderer

    g = goal_scene
    R_wc, c = g.camera.T_wc[:3, :3], g.camera.T_wc[:3, 3]
    ray = (g.T_wo_goal[:3, 3] - c) / np.linalg.norm(g.T_wo_goal[:3, 3] - c)

    def off_ray(T: np.ndarray) -> float:
        v = T[:3, 3] - c
        return float(np.linalg.norm(v - (v @ ray) * ray))

    T0 = make_T(t=0.006 * R_wc[:, 0] - 0.005 * R_wc[:, 1] + 0.01 * R_wc[:, 2]) @ g.T_wo_goal
    with HypothesisRenderer(g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth,
                            scene_rgb=g.s0.rgb) as hr:
        T1 = hr.centre_on_mask(T0, iterations=2)
        assert off_ray(T0) > 0.006 and off_ray(T1) < 0.0015, (off_ray(T0), off_ray(T1))
        assert abs(R_wc[:, 2] @ (T1[:3, 3] - T0[:3, 3])) < 1e-9  # only parallel to the image plane
        np.testing.assert_allclose(T1[:3, :3], T0[:3, :3])
        hr.set_resolution(112)
        turned = T0 @ make_T(rot_z(np.radians(10.0)))
        assert hr.score(hr.centre_on_mask(turned)).total > hr.score(turned).total


def test_depth_model_and_scale_fit(goal_scene):
    """The render score predicts the depth smoothed across the silhouette (as the depth model does),
    and a pose fitted by its image alone at the wrong distance is moved back by the depth."""
    from imengine_core.perception.depth import bleed_edges
    from imengine_core.perception.pose import HypothesisRenderer

    g = goal_scene
    bled = bleed_edges(g.goal.depth, 3, 0.02)
    args = (g.target, g.camera, g.goal.rgb, g.goal.mask("target"), bled, g.s0.depth)
    with HypothesisRenderer(*args, depth_tolerance=0.003) as plain, \
            HypothesisRenderer(*args, depth_tolerance=0.003, depth_smoothing_px=3.0) as model:
        assert model.score(g.T_wo_goal).depth > plain.score(g.T_wo_goal).depth + 0.05
        c = g.camera.T_wc[:3, 3]
        T_far = g.T_wo_goal.copy()
        T_far[:3, 3] = c + 1.04 * (g.T_wo_goal[:3, 3] - c)  # 4% farther along its ray: the image of a 4% larger target
        T_fit, s, agree = model.fit_scale(T_far, np.linspace(0.93, 1.07, 29))
        assert abs(s - 1 / 1.04) < 0.011, s
        assert np.linalg.norm(T_fit[:3, 3] - g.T_wo_goal[:3, 3]) < 0.006
        np.testing.assert_allclose(T_fit[:3, :3], g.T_wo_goal[:3, :3], atol=1e-9)
        assert model.fit_scale(g.T_wo_goal, np.linspace(0.93, 1.07, 29))[1] == pytest.approx(1.0, abs=0.006)
