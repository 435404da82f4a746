import numpy as np
import pytest

import imengine_core
import imengine_core.assets.grasp  # noqa: F401  (registers the grasp objects)
from imengine_core.assets.registry import build_asset
from imengine_core.physics.grasp_sim import GraspSimulator
from imengine_core.physics.grasp_types import GraspSearchConfig, GraspTarget
from imengine_core.physics.pregrasp import initial_mean, pregrasp_penetration
from imengine_core.robots.retarget import TIP_IDX, HandKeypoints, retarget
from imengine_core.robots.shadow_hand import load_shadow_hand
from imengine_core.trajectory.hand_approach import (
    GROUPS,
    ApproachSettings,
    HandClearance,
    plan_hand_approach,
    standoff_direction,
)

from .test_arm_hand import side_grasp


@pytest.fixture(scope="module")
def bottle(cache_dir):
    hand = load_shadow_hand()
    asset = build_asset("spray_bottle", None, cache_dir)
    sim = GraspSimulator(hand, asset)
    # The search's collision-free pre-grasp of a side power grasp (its retargeted thumb starts
    # inside the bottle).
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033)
    J = hand.keypoints_w(T, q)
    tgt = GraspTarget(retarget(hand, HandKeypoints(J)), J[TIP_IDX])
    _, T_pre, q_pre, _ = sim.clip(initial_mean(sim, tgt, GraspSearchConfig(dq0=0.8)))
    return hand, sim, HandClearance(hand, asset, sim.T_wo0), T_pre, q_pre


def shifted(T, v, s):
    out = T.copy()
    out[:3, 3] += s * v
    return out


def test_distances_agree_with_the_simulators_penetration(bottle):
    hand, sim, hc, T, q = bottle
    d = hc.distances(T, q)
    assert d.shape == (len(GROUPS),) and d.min() > -GraspSearchConfig().penetration_tol
    assert max(0.0, -d.min()) == pytest.approx(pregrasp_penetration(sim, T, q), abs=2e-4)
    # pushed 15 mm into the bottle along the palm normal: the hand penetrates by as much as
    # MuJoCo's contacts in the grasp simulator (an independent model of the same scene) say
    T_in = shifted(T, T[:3, 1], -0.015)
    d_in = hc.distances(T_in, q)
    assert d_in.min() < -0.005
    assert -d_in.min() == pytest.approx(pregrasp_penetration(sim, T_in, q), abs=1e-3)


def test_side_grasp_is_reached_straight_in_with_the_fingers_opened(bottle):
    hand, sim, hc, T, q = bottle
    st = ApproachSettings()
    ranked = plan_hand_approach(hc, T, q, st)
    best = ranked[0]
    assert best.clear and best.shortfall == 0.0
    assert np.allclose(best.direction, standoff_direction(T))  # the first preference is clear
    assert all(a.direction[2] >= -0.2 for a in ranked)  # never backs off into the table
    assert [a.clear for a in ranked] == sorted([a.clear for a in ranked], reverse=True)
    # re-checked densely in the grasp simulator: nothing penetrates on the way in or while the
    # fingers go from the approach shape to q_pre
    base = pregrasp_penetration(sim, T, q)  # the pre-grasp's own (within the search's tolerance)
    for s in np.linspace(0.0, best.standoff, 60):
        assert pregrasp_penetration(sim, shifted(T, best.direction, s), best.q_approach) <= base + 2e-4
    for t in np.linspace(0.0, 1.0, 30):
        assert pregrasp_penetration(sim, T, best.q_approach + t * (q - best.q_approach)) <= base + 2e-4
    assert np.min(hc.distances(shifted(T, best.direction, best.standoff), best.q_approach)) >= st.free_clearance


def test_candidates_are_ranked_by_shortfall(bottle):
    hand, sim, hc, T, q = bottle
    # The fingers curled through the bottle: every candidate reports its shortfall, the
    # ranking puts the smallest first.
    q_bad = hand.couple(q + 1.2 * hand.closing_dir)
    assert pregrasp_penetration(sim, T, q_bad) > 0.002
    ranked = plan_hand_approach(hc, T, q_bad)
    short = [a.shortfall for a in ranked if not a.clear]
    assert short == sorted(short)
    for a in ranked:
        assert a.clear == (a.shortfall == 0.0)
        assert a.standoff in ApproachSettings().standoffs
