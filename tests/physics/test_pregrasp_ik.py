import mujoco
import numpy as np
import pytest

import imengine_core
import imengine_core.assets.grasp  # noqa: F401  (registers the grasp objects)
from imengine_core.assets.registry import build_asset
from imengine_core.physics.grasp_sim import GraspSimulator
from imengine_core.physics.grasp_types import GraspSearchConfig
from imengine_core.physics.pregrasp import collision_free_pregrasp, inward_thickness, pregrasp_penetration
from imengine_core.physics.pregrasp_ik import pregrasp_ik
from imengine_core.robots.retarget import TIP_IDX
from imengine_core.robots.shadow_hand import load_shadow_hand

from .test_grasp_search import side_grasp


@pytest.fixture(scope="module")
def setup(cache_dir):
    hand = load_shadow_hand()
    return hand, GraspSimulator(hand, build_asset("spray_bottle", None, cache_dir))


def test_palm_inside_the_object_is_moved_out_with_fingertips_kept_near_their_targets(setup):
    hand, sim = setup
    cfg = GraspSearchConfig()
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033, gap=0.004)
    T, q = collision_free_pregrasp(sim, T, hand.couple(q + 0.2 * hand.closing_dir), cfg.penetration_tol)
    assert pregrasp_penetration(sim, T, q) <= cfg.penetration_tol
    tips = hand.keypoints_w(T, q)[list(TIP_IDX)]  # fingertip targets of a clear grasp
    T_in = T.copy()
    T_in[:3, 3] -= 0.012 * T[:3, 1]  # the palm pushed 12 mm towards the bottle
    assert pregrasp_penetration(sim, T_in, q) > 0.005
    margins = sim.model.geom_margin.copy()
    r = pregrasp_ik(sim, T_in, q, tips, np.array(cfg.tip_weights))
    assert pregrasp_penetration(sim, r.T_wr, r.q) <= cfg.penetration_tol
    assert r.max_penetration <= cfg.penetration_tol
    # The wrist went back out (along +y, the palm normal) instead of the fingers opening away.
    assert (r.T_wr[:3, 3] - T_in[:3, 3]) @ T[:3, 1] > 0.005
    assert np.all(r.tip_errors < 0.01)  # the fingertips still at their targets
    assert np.array_equal(sim.model.geom_margin, margins)  # the simulator's model is untouched


def test_fingertip_resting_within_tolerance_counts_as_touching(setup):
    hand, sim = setup
    cfg = GraspSearchConfig()
    d = sim._data()
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033, gap=0.004)
    pregrasp_penetration(sim, T, q)
    g_obj = sim._object_geoms
    tip = [g for g in sim._tip_geoms if sim.geom_tip[g] == 1][0]  # the index fingertip
    fromto = np.zeros(6)

    def gap_of(T_):
        pregrasp_penetration(sim, T_, q)
        dist = [mujoco.mj_geomDistance(sim.model, d, int(tip), int(g), 0.2, fromto) for g in g_obj]
        k = int(np.argmin(dist))
        mujoco.mj_geomDistance(sim.model, d, int(tip), int(g_obj[k]), 0.2, fromto)
        return dist[k], fromto[3:] - fromto[:3]

    # Translate the hand towards the bottle until the index fingertip is 1 mm from it.
    gap, v = gap_of(T)
    T_ = T.copy()
    T_[:3, 3] += (gap - 0.001) * v / np.linalg.norm(v)
    gap, _ = gap_of(T_)
    assert 0.0005 < gap < 0.0015
    assert not any(sim.geom_tip[c.geom1] == 1 or sim.geom_tip[c.geom2] == 1 for c in d.contact[:d.ncon])
    _, _, near = sim._contacts(d, cfg.contact_dist)
    assert 1 in near
    _, _, strict = sim._contacts(d, 0.0005)
    assert 1 not in strict


def test_inward_thickness_is_the_chord_through_the_object(setup):
    hand, sim = setup
    mesh = sim._visual_mesh()
    # Points on the bottle's side at mid height, in the world (the bottle stands at the origin).
    lo, hi = mesh.bounds
    z = 0.5 * (lo[2] + hi[2])
    r = 0.5 * (hi[0] - lo[0])
    p = np.array([[r, 0.0, z], [0.0, -r, z]]) @ sim.T_wo0[:3, :3].T + sim.T_wo0[:3, 3]
    n = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]) @ sim.T_wo0[:3, :3].T
    th = inward_thickness(sim, p, n)
    assert np.allclose(th, 2 * r, atol=0.004)
    # From outside, pointing away from the object: the ray never meets it.
    assert np.isinf(inward_thickness(sim, p[:1] + 0.05 * n[:1], -n[:1]))[0]


def test_closing_targets_move_the_wrist_to_where_the_closed_fingers_reach_them(setup):
    hand, sim = setup
    cfg = GraspSearchConfig()
    w = np.array(cfg.tip_weights)
    closing = hand.closing_dir != 0
    # A clear open pre-grasp and the same hand closed 0.15 rad: both shapes' fingertips are the
    # targets, so one wrist pose reaches both.
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033, gap=0.01)
    T, q = collision_free_pregrasp(sim, T, q, cfg.penetration_tol)
    q_c = hand.couple(np.where(closing, q + 0.15 * hand.closing_dir, q))
    pre_tips = hand.keypoints_w(T, q)[list(TIP_IDX)]
    close_tips = hand.keypoints_w(T, q_c)[list(TIP_IDX)]
    # Start 15 mm off along the palm's x (sideways): the open fingertips alone can be met by
    # bending the fingers sideways, the closed ones only by moving the wrist back.
    T0 = T.copy()
    T0[:3, 3] += 0.015 * T[:3, 0]
    plain = pregrasp_ik(sim, T0, q, pre_tips, w)
    assert plain.q_close is None and plain.close_tip_errors is None
    r = pregrasp_ik(sim, T0, q, pre_tips, w, close_tips_w=close_tips, close_joints=closing, q_close0=q)
    assert r.max_penetration <= cfg.penetration_tol
    assert np.all(r.close_tip_errors[:3] < 0.004)  # thumb, index, middle close onto their targets
    assert np.linalg.norm(r.T_wr[:3, 3] - T[:3, 3]) < np.linalg.norm(T0[:3, 3] - T[:3, 3])
    # Joints the closing does not move (abduction, thumb rotation) are shared by both shapes.
    assert np.allclose(r.q_close[~closing], r.q[~closing])
    # The closed shape at the plain solve's wrist misses by more.
    from imengine_core.robots.retarget import fingertip_ik
    q_plain = fingertip_ik(hand, plain.T_wr, close_tips, q_c, movable=closing, tip_weights=w)
    err_plain = np.linalg.norm(hand.keypoints_w(plain.T_wr, q_plain)[list(TIP_IDX)] - close_tips, axis=1)
    assert (w * r.close_tip_errors).sum() < (w * err_plain).sum()
