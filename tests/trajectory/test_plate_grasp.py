"""Tilted rim pinches on a plate lying flat: the geometry read from the hull, the pairs, and a real pick."""

import numpy as np
import pytest

from imengine_core.assets.registry import build_asset
from imengine_core.geometry.se3 import inv_T, make_T, rot_x, transform_points
from imengine_core.trajectory.grasp_pose import GripperProxy, sample_grasps
from imengine_core.trajectory.plate_grasp import rim_geometry, rim_pinch_pairs

# The thinnest plate of the goal benchmark (dish2-1): the rim's edge 10.5 mm above the table.
THIN = {"radius": 0.1182, "height": 0.0156, "foot_fraction": 0.5794, "thickness": 0.0051, "mass": 0.6071}


@pytest.fixture(scope="module")
def plate(cache_dir):
    return build_asset("plate", {}, cache_dir)


@pytest.fixture(scope="module")
def thin(cache_dir):
    return build_asset("plate", THIN, cache_dir)


def _flat(asset, xy=(0.0, 0.0)):
    return make_T(None, [xy[0], xy[1], -asset.mesh.vertices[:, 2].min()])


def test_rim_geometry_is_read_from_the_hull(plate, thin):
    for asset, p in ((plate, {"radius": 0.11, "height": 0.02, "foot_fraction": 0.55, "thickness": 0.004}),
                     (thin, THIN)):
        g = rim_geometry(asset)
        assert g.radius == pytest.approx(p["radius"], abs=1e-4)
        assert g.edge_z == pytest.approx(p["height"] - p["thickness"], abs=1e-4)
        assert g.top_z == pytest.approx(p["height"], abs=1e-4)
        assert g.foot_radius == pytest.approx(p["foot_fraction"] * p["radius"], abs=1e-4)
        slope = np.arctan((p["height"] - p["thickness"]) / (p["radius"] * (1 - p["foot_fraction"])))
        assert g.underside_slope == pytest.approx(slope, abs=1e-3)


def test_pinch_pairs_join_the_rim_edge_to_the_top(plate):
    g = rim_geometry(plate)
    gp = GripperProxy()
    tip = gp.pad_z + gp.pad_half[2]
    c, d, depth = rim_pinch_pairs(plate, tip, lead=0.0)
    assert len(c) > 0 and depth == pytest.approx(tip - 0.002)
    p1 = c - d / 2
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    # The lower jaw's face meets the edge under the rim.
    assert np.allclose(np.linalg.norm(p1[:, :2], axis=1), g.radius, atol=1e-9) and np.allclose(p1[:, 2], g.edge_z)
    # At the opening |d| the upper pad's inner tip edge (TCP at depth behind c, tip past it) lies on the top plane,
    # inside the rim: the upper jaw touches the top exactly when the lower one touches the edge.
    z = np.cross(u, np.cross(u, [0.0, 0.0, -1.0]))  # approach: down, projected normal to the closing axis
    z = -z / np.linalg.norm(z, axis=1, keepdims=True)
    assert np.all(z[:, 2] < 0) and np.allclose(np.einsum("ij,ij->i", z, u), 0.0, atol=1e-9)
    tip_upper = c - depth * z + d / 2 + tip * z
    assert np.allclose(tip_upper[:, 2], g.top_z, atol=1e-9)
    assert np.all(np.linalg.norm(tip_upper[:, :2], axis=1) < g.radius)
    # The lower jaw closes up and inwards, tilted between the underside's slope and the friction cone.
    tilt = np.degrees(np.arccos(u[:, 2]))
    assert tilt.min() >= np.degrees(g.underside_slope) + 4.0 - 1e-9
    assert tilt.max() <= np.degrees(np.arctan(1.5)) - 10.0 + 1e-9
    radial = p1[:, :2] / np.linalg.norm(p1[:, :2], axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", u[:, :2], radial) < 0)


def test_tilts_outside_the_cones_are_dropped(plate):
    g = rim_geometry(plate)
    slope = np.degrees(g.underside_slope)
    c, d, _ = rim_pinch_pairs(plate, 0.02, tilts_deg=(slope - 1.0, slope + 10.0, 60.0), n_azimuth=8)
    tilt = np.degrees(np.arccos(d[:, 2] / np.linalg.norm(d, axis=1)))
    assert len(c) == 8 and np.allclose(tilt, slope + 10.0)
    assert len(rim_pinch_pairs(plate, 0.02, tilts_deg=(60.0,))[0]) == 0


def test_a_flat_thin_plate_is_pinched_at_the_rim_clear_of_table_and_plate(thin):
    T0 = _flat(thin)
    goal = make_T(rot_x(np.pi / 2), [0.0, 0.0, 0.2])
    kw = {"n_pairs": 60}
    # The antipodal pairs alone give nothing on this plate: the pinch is what makes it graspable.
    assert sample_grasps(thin, T0, goal, None, None, rim_pinch=False, **kw) == []
    grasps = sample_grasps(thin, T0, goal, None, None, **kw)
    assert grasps and all(g.part == "rim_pinch" for g in grasps)
    gp = GripperProxy()
    v = np.concatenate([h.vertices for h in thin.collision])
    for g in grasps[:5]:
        T_wg = T0 @ g.T_og
        opening = g.width + g.open_margin
        assert T_wg[:3, 2] @ [0, 0, -1] > 0.4  # down and inwards from outside the rim
        pts = transform_points(T_wg, gp.points(opening))
        assert pts[:, 2].min() >= 0.0
        v_g = transform_points(inv_T(g.T_og), v)
        assert not any(np.all(np.abs(v_g - c) < h, axis=1).any() for c, h in gp.boxes(opening))


@pytest.fixture(scope="module")
def carried(cache_dir, thin):
    """The xArm7 picks the thin plate off the table by a rim pinch and lays it flat on the test shelf."""
    from imengine_core.sim.scene import SceneLayout, SceneObject
    from imengine_core.trajectory.goal_trajectory import plan_arm_trajectory
    from tests.trajectory.test_arm import (  # registers the test shelf
        T_WA,
        vertical_insertion,
    )

    shelf = build_asset("_arm_test_shelf", {}, cache_dir)
    T_start = _flat(thin, (0.16, 0.16))
    T_goal = make_T(None, [T_WA[0, 3], T_WA[1, 3], 0.12 - thin.mesh.vertices[:, 2].min()])
    layout = SceneLayout([SceneObject("anchor", shelf, T_WA, fixed=True), SceneObject("target", thin, T_start)])
    return plan_arm_trajectory(layout, T_goal, vertical_insertion(T_goal)), T_start, T_goal


def test_the_arm_picks_a_flat_plate_by_the_rim_and_places_it(carried):
    res, T_start, T_goal = carried
    assert res.ok, res.reason
    rep = res.replay
    assert rep.grasped and rep.final_pos_err <= 0.01 and rep.final_rot_err_deg <= 5.0
    # Carried, not pushed: lifted above the shelf top while held, and far from its start.
    assert rep.object_pose[:, 2].max() > T_goal[2, 3] + 0.03
    assert np.linalg.norm(rep.object_pose[-1, :3] - T_start[:3, 3]) > 0.2
    assert next(t for t in res.tries if t["step"] == "replay" and not t["reason"])["part"] == "rim_pinch"
