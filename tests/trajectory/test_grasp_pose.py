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
