"""Render-and-compare treats poses of an untextured target of revolution that differ by a turn about its axis as one."""

import numpy as np

from imengine_core.assets.registry import build_asset
from imengine_core.geometry.se3 import make_T, rot_x, rot_z
from imengine_core.perception.pose import _distinct, continuous_symmetry_axis


def test_symmetry_axis_only_for_untextured_targets_of_revolution(cache_dir, goal_scene):
    plate = build_asset("plate", {}, cache_dir=cache_dir)
    bottle = build_asset("wine_bottle", {}, cache_dir=cache_dir)  # a label shows the turn about its axis
    assert np.allclose(continuous_symmetry_axis(plate), [0.0, 0.0, 1.0])
    assert continuous_symmetry_axis(bottle) is None
    assert continuous_symmetry_axis(goal_scene.target) is None  # no symmetry declared


def test_distinct_merges_turns_about_the_symmetry_axis():
    T0 = make_T(rot_x(0.4), [0.1, 0.0, 0.05])
    turned = T0 @ make_T(rot_z(1.5))  # 86 deg about the object's z axis
    tilted = T0 @ make_T(rot_x(0.6))  # 34 deg about its x axis
    hyps = [(0, (3.0, T0)), (1, (2.0, turned)), (2, (1.0, tilted))]
    assert len(_distinct(hyps)) == 3
    kept = _distinct(hyps, symmetry_axis=np.array([0.0, 0.0, 1.0]))
    assert [h[0] for h in kept] == [0, 2]
