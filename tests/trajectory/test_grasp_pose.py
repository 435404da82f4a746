"""Antipodal grasps on flat and lying targets: from above, pads clear of the table."""

import numpy as np
import pytest

from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.geometry.se3 import make_T, rot_x, transform_points
from imengine_core.trajectory.grasp_pose import (
    GripperProxy,
    antipodal_pairs,
    part_terms,
    sample_grasps,
)


class _Empty(AssetParams):
    pass


RADIUS, LENGTH = 0.009, 0.12

if "_grasp_test_rod" not in registry():
    @register("_grasp_test_rod", _Empty)
    def _rod(p) -> AssetDesign:
        m = P.cylinder(RADIUS, LENGTH, center=(0, 0, LENGTH / 2))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=0.05)


# The rod lies on its side (axis along world y), touching the table; the goal is 20 cm up, standing.
T_START = make_T(rot_x(np.pi / 2), [0.0, LENGTH / 2, RADIUS])
T_GOAL = make_T(t=[0.0, 0.0, 0.2])


@pytest.fixture(scope="module")
def rod(cache_dir):
    return build_asset("_grasp_test_rod", {}, cache_dir)


def test_pairs_span_the_rod(rod):
    _, d = antipodal_pairs(rod, 400, 0.085)
    w = np.linalg.norm(d, axis=1)
    assert len(w) > 20
    # Across the rod the width is its diameter.
    across = np.abs(d[:, 2]) / w < 0.1
    assert across.any() and np.allclose(w[across], 2 * RADIUS, atol=1.5e-3)


def test_lying_rod_is_grasped_from_above_clear_of_the_table(rod):
    grasps = sample_grasps(rod, T_START, T_GOAL, None, None)
    assert grasps, "no grasp on a rod lying on the table"
    gp = GripperProxy()
    assert (T_START @ grasps[0].T_og)[:3, 2] @ [0, 0, -1] > 0.85  # the best approaches from above (< 32 deg)
    for g in grasps[:5]:
        T_wg = T_START @ g.T_og
        assert T_wg[:3, 2] @ [0, 0, -1] > 0.5  # the next (diverse) ones within 60 deg of it
        pts = transform_points(T_wg, gp.points(min(gp.stroke, g.width + g.open_margin)))
        assert pts[:, 2].min() > 0.0
        assert abs(g.width - 2 * RADIUS) < 2e-3


def test_without_backing_off_the_pads_would_hit_the_table(rod):
    # The pads reach 20 mm past the TCP, more than the rod's 9 mm centre height.
    assert not any(
        (T_START @ g.T_og)[:3, 2] @ [0, 0, -1] > 0.9
        for g in sample_grasps(rod, T_START, T_GOAL, None, None, depths=(0.0,))
    )


# ----------------------------------------------------------------------------- part-aware grasps


def _on_table(asset, xy=(0.0, 0.0)):
    """``(4, 4)`` pose resting on the table at ``xy`` in the asset's rest orientation."""
    R = asset.rest_rotation
    z = -(asset.mesh.vertices @ R.T)[:, 2].min()
    return make_T(R, [xy[0], xy[1], z])


@pytest.fixture(scope="module")
def mug(cache_dir):
    return build_asset("mug", {}, cache_dir)


@pytest.fixture(scope="module")
def bottle(cache_dir):
    return build_asset("wine_bottle", {}, cache_dir)


@pytest.fixture(scope="module")
def scissors(cache_dir):
    return build_asset("scissors", {}, cache_dir)


@pytest.fixture(scope="module")
def plate(cache_dir):
    return build_asset("plate", {}, cache_dir)


def test_mug_part_model_takes_the_cup_wall_not_the_handle(mug):
    sc = mug.annotations.scalars
    R, H, rod = sc["radius"], sc["height"], sc["handle_rod_radius"]
    apex = mug.annotations.points["handle_apex"]
    centres = np.array([[-R + 0.002, 0.0, 0.9 * H], apex])
    d = np.array([[0.004, 0.0, 0.0], [2 * rod, 0.0, 0.0]])  # across the wall; across the handle rod
    allowed, bonus, part = part_terms(mug, centres, d)
    assert allowed.tolist() == [True, False] and part.tolist() == ["cup_rim", "handle"]


def test_mug_grasps_hold_the_cup_by_its_wall(mug):
    T0 = _on_table(mug)
    grasps = sample_grasps(mug, T0, make_T(t=[0.0, 0.0, 0.25]) @ T0, None, None, n_pairs=60)
    assert grasps and all(g.part == "cup_rim" for g in grasps)
    R = mug.annotations.scalars["radius"]
    for g in grasps[:5]:
        # The pads' contact midpoint (TCP advanced to the contacts) lies within the cup's radius.
        for depth in (0.0, 0.019):
            c = g.T_og[:3, 3] + depth * g.T_og[:3, 2]
            if np.linalg.norm(c[:2]) < R + 0.003:
                break
        else:
            pytest.fail(f"grasp centre {g.T_og[:3, 3]} off the cup")


def test_lying_bottle_is_taken_by_the_neck(bottle):
    T0 = _on_table(bottle)
    grasps = sample_grasps(bottle, T0, make_T(t=[0.0, 0.0, 0.25]) @ T0, None, None, n_pairs=80)
    assert grasps and grasps[0].part == "neck"
    z_tcp = grasps[0].T_og[:3, 3] @ bottle.annotations.axes["bottle_axis"]
    assert z_tcp > bottle.annotations.scalars["body_height"]
    # Its pads stay above the table at the start.
    gp = GripperProxy()
    pts = transform_points(T0 @ grasps[0].T_og, gp.points(grasps[0].width + grasps[0].open_margin))
    assert pts[:, 2].min() > 0.0


def test_scissors_are_never_taken_by_the_blades(scissors):
    blade = np.array([[0.05, 0.0, 0.001]])
    allowed, _, part = part_terms(scissors, blade, np.array([[0.0, 0.0, 0.002]]))
    assert not allowed[0] and part[0] == "blades"
    T0 = _on_table(scissors)
    grasps = sample_grasps(scissors, T0, make_T(t=[0.0, 0.0, 0.25]) @ T0, None, None, n_pairs=60)
    assert all(g.part == "loops" for g in grasps)


def test_a_thin_rim_between_proxy_points_is_caught_by_the_vertex_check():
    gp = GripperProxy()
    opening = 0.03
    # A 2 mm sheet through the middle of the left pad, parallel to its face, between the sampled points.
    pad_y = opening / 2 + gp.pad_half[1]
    sheet = P.box((0.004, 0.002, 0.004), center=(0.0027, pad_y, -0.0067))
    pts = gp.points(opening, 5)
    from imengine_core.trajectory.grasp_pose import _inside_any, _Pieces, _verts_in_boxes
    assert not _inside_any(pts, _Pieces([sheet]), 0.0)  # the sparse points miss it
    assert _verts_in_boxes(np.asarray(sheet.vertices), gp.boxes(opening), 0.0)


def test_plate_grasps_never_put_a_pad_through_the_rim(plate):
    """A plate flat on the table: every grasp returned keeps the open pads out of the plate and above the
    table along the whole approach. (With the 10 mm pads, the 120 mm palm and the rim's underside 16 mm
    above the table no antipodal grasp is left on the default plate: the candidates that the point-only
    check let through all have plate vertices inside a pad. The tilted rim pinches are what remain.)"""
    T0 = _on_table(plate)
    goal = make_T(rot_x(np.pi / 2), [0.0, 0.0, 0.2])
    gp = GripperProxy()
    v = np.concatenate([h.vertices for h in plate.collision])
    loose = sample_grasps(plate, T0, goal, None, None, clearance=-0.004, approach_sweep=(), n_pairs=60,
                          rim_pinch=False)
    assert loose, "without the vertex check the sampler finds penetrating rim grasps"
    for g in loose:
        v_g = transform_points(np.linalg.inv(g.T_og), v)
        assert any(np.all(np.abs(v_g - c) < h, axis=1).any() for c, h in gp.boxes(g.width + g.open_margin))
    assert sample_grasps(plate, T0, goal, None, None, n_pairs=60, rim_pinch=False) == []
    clean = sample_grasps(plate, T0, goal, None, None, n_pairs=60)
    assert clean and all(g.part == "rim_pinch" for g in clean)
    for g in clean:
        v_g = transform_points(np.linalg.inv(g.T_og), v)
        assert not any(np.all(np.abs(v_g - c) < h, axis=1).any() for c, h in gp.boxes(g.width + g.open_margin))
        assert transform_points(T0 @ g.T_og, gp.points(g.width + g.open_margin))[:, 2].min() > 0.0


if "_grasp_test_post" not in registry():
    @register("_grasp_test_post", _Empty)
    def _post(p) -> AssetDesign:
        m = P.box([0.02, 0.02, 0.3], center=(0, 0, 0.15))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=1.0)


def test_grasps_that_only_graze_the_anchor_are_the_fallback(rod, cache_dir):
    """With a margin to the anchor that no grasp keeps, the grasps outside the anchor's pieces (margin 0)
    come back instead of none; with a margin some keep, only those do."""
    post = build_asset("_grasp_test_post", {}, cache_dir)
    T_wa = make_T(t=[0.05, 0.0, 0.0])  # a post 5 cm from the standing rod at the goal
    kw = {"n_pairs": 40, "n_approach": 8}
    grazing = sample_grasps(rod, T_START, T_GOAL, post, T_wa, anchor_clearance=0.0, **kw)
    assert grazing and all(g.anchor_clearance >= 0.0 for g in grazing)
    # Every proxy point is within 20 cm of the post, so no grasp keeps that margin: the grazing ones come back.
    far = sample_grasps(rod, T_START, T_GOAL, post, T_wa, anchor_clearance=0.2, **kw)
    assert [g.T_og.tolist() for g in far] == [g.T_og.tolist() for g in grazing]
    # A margin that some grasps keep: only those, no fallback.
    some = sample_grasps(rod, T_START, T_GOAL, post, T_wa, anchor_clearance=0.01, **kw)
    assert some and all(g.anchor_clearance >= 0.01 - 1e-9 for g in some)
    assert len(some) <= len(grazing)
