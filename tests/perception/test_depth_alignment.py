import numpy as np
import pytest

from imengine_core.backends import make_depth_estimator
from imengine_core.errors import ImEngineError
from imengine_core.perception.alignment import align_depth, visible_anchor_mask
from imengine_core.perception.depth import DepthConfig
from imengine_core.simulated.depth import SimulatedDepth


def test_default_config_is_the_benchmark_definition():
    c = DepthConfig()
    assert c.backend == "simulated"
    assert c.scale_range == (0.5, 2.0) and c.shift_range == (-0.3, 0.3)
    assert c.warp_amplitude == 0.02 and c.noise_std == 0.003 and c.bleed_px > 0


def test_config_from_yaml_names_bad_field(tmp_path):
    p = tmp_path / "d.yaml"
    p.write_text("noise_std: 0.001\nwarp_amplitude: 0.0\n")
    assert DepthConfig.from_yaml(p).noise_std == 0.001
    p.write_text("noise_sdt: 0.001\n")
    with pytest.raises(ImEngineError, match="noise_sdt"):
        DepthConfig.from_yaml(p)


def test_simulated_depth_needs_sidecar(goal_scene):
    with pytest.raises(ImEngineError, match="sidecar"):
        make_depth_estimator().estimate(goal_scene.goal.rgb, {}, np.random.default_rng(0))


def _anchor_region(g):
    return visible_anchor_mask(g.s0.mask("anchor"), g.goal.mask("target"))


def test_alignment_recovers_known_affine(goal_scene):
    g = goal_scene
    est = SimulatedDepth(DepthConfig(warp_amplitude=0.0))
    for seed in range(3):
        dm = est.estimate(g.goal.rgb, {"depth": g.goal.depth}, np.random.default_rng(seed))
        s, b = est.last_affine
        res = align_depth(dm, g.s0.depth, _anchor_region(g))
        assert res.accepted, res
        assert abs(res.alpha * s - 1.0) < 0.01  # alpha = 1/s within 1 %
        assert abs(res.beta + b / s) < 0.005  # beta = -b/s within 5 mm


def test_alignment_with_benchmark_corruption(goal_scene):
    g = goal_scene
    m = _anchor_region(g)
    for seed in range(3):
        dm = SimulatedDepth().estimate(g.goal.rgb, {"depth": g.goal.depth}, np.random.default_rng(seed))
        res = align_depth(dm, g.s0.depth, m)
        assert res.accepted and res.inlier_ratio > 0.9
        err = np.abs(res.apply(dm) - g.s0.depth)[m]
        assert np.median(err) < 0.005  # aligned depth on the visible anchor within 5 mm


def test_robust_estimator_survives_outliers_where_lstsq_fails(goal_scene):
    g = goal_scene
    m = _anchor_region(g)
    est = SimulatedDepth(DepthConfig(warp_amplitude=0.0))
    rng = np.random.default_rng(5)
    dm = est.estimate(g.goal.rgb, {"depth": g.goal.depth}, rng)
    s, b = est.last_affine
    bad = dm.copy()
    idx = np.flatnonzero(m)
    out = rng.choice(idx, int(0.3 * len(idx)), replace=False)
    bad.flat[out] += rng.uniform(0.1, 0.5, len(out)) * s  # 30 % gross outliers (10-50 cm)
    rob = align_depth(bad, g.s0.depth, m, method="ransac")
    ls = align_depth(bad, g.s0.depth, m, method="lstsq")
    assert abs(rob.alpha * s - 1.0) < 0.01 and abs(rob.beta + b / s) < 0.005
    assert abs(ls.alpha * s - 1.0) > 0.01 or abs(ls.beta + b / s) > 0.005
    assert 0.6 < rob.inlier_ratio < 0.75


@pytest.mark.parametrize("shift", [[0.0, 0.04, 0.0], [0.03, 0.0, 0.0]])
def test_moved_anchor_is_flagged(goal_scene, shift):
    from imengine_core.geometry.se3 import make_T

    from .conftest import T_WA, layout_for, render_layout

    g = goal_scene
    moved = render_layout(
        layout_for(g.target, g.anchor, g.T_wo_goal, T_wa=make_T(t=shift) @ T_WA), g.camera
    )
    dm = SimulatedDepth().estimate(moved.rgb, {"depth": moved.depth}, np.random.default_rng(0))
    res = align_depth(dm, g.s0.depth, visible_anchor_mask(g.s0.mask("anchor"), moved.mask("target")))
    assert not res.accepted and res.reason == "anchor_changed", res


def test_alignment_input_checks():
    with pytest.raises(ValueError, match="shapes"):
        align_depth(np.ones((4, 4)), np.ones((4, 5)), np.ones((4, 4), bool))
    r = align_depth(np.ones((4, 4)), np.ones((4, 4)), np.zeros((4, 4), bool))
    assert not r.accepted and r.reason == "anchor_not_visible"
