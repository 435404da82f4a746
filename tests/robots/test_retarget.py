import numpy as np
import pytest

import imengine_core  # noqa: F401
from imengine_core.geometry.se3 import make_T, rot_x, rot_z
from imengine_core.robots.retarget import TIP_IDX, HandKeypoints, fingertip_ik, retarget
from imengine_core.robots.shadow_hand import load_shadow_hand


@pytest.fixture(scope="module")
def hand():
    return load_shadow_hand()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_retarget_recovers_known_pose(hand, seed):
    rng = np.random.default_rng(seed)
    q = hand.couple(rng.uniform(hand.q_lower, hand.q_upper) * 0.7)
    T = make_T(rot_z(rng.uniform(-3, 3)) @ rot_x(rng.uniform(-1, 1)), rng.normal(size=3) * 0.2)
    res = retarget(hand, HandKeypoints(hand.keypoints_w(T, q)))
    assert res.tip_errors.max() < 0.01
    assert np.all(res.q >= hand.q_lower - 1e-9) and np.all(res.q <= hand.q_upper + 1e-9)


def test_limits_enforced_for_unreachable_target(hand):
    q = np.zeros(hand.nq)
    J = hand.keypoints_w(np.eye(4), q)
    J[8] += np.array([0.0, 0.08, 0.0])  # index tip bent backwards: beyond the joint limits
    res = retarget(hand, HandKeypoints(J))
    assert np.all(res.q >= hand.q_lower - 1e-9) and np.all(res.q <= hand.q_upper + 1e-9)
    assert res.tip_errors[1] > 0.01


def test_bad_shape_names_field():
    with pytest.raises(ValueError, match="joints_w"):
        HandKeypoints(np.zeros((20, 3)))


@pytest.mark.parametrize("seed", [0, 1])
def test_fingertip_ik_reproduces_shadowhand_fingertips(hand, seed):
    rng = np.random.default_rng(seed)
    q = hand.couple(rng.uniform(hand.q_lower, hand.q_upper) * 0.6)
    T = make_T(rot_z(rng.uniform(-3, 3)) @ rot_x(rng.uniform(-1, 1)), rng.normal(size=3) * 0.2)
    tips = hand.keypoints_w(T, q)[TIP_IDX]
    q_fit = fingertip_ik(hand, T, tips, hand.couple(np.zeros(hand.nq)), reg=0.0)
    err = np.linalg.norm(hand.keypoints_w(T, q_fit)[TIP_IDX] - tips, axis=1)
    assert err.max() < 0.01
    assert np.all(q_fit >= hand.q_lower - 1e-9) and np.all(q_fit <= hand.q_upper + 1e-9)


def test_fingertip_ik_holds_joints_that_are_not_movable(hand):
    q0 = hand.couple(0.3 * hand.q_upper)
    tips = hand.keypoints_w(np.eye(4), hand.couple(0.8 * hand.q_upper))[TIP_IDX]
    movable = hand.closing_dir != 0
    q = fingertip_ik(hand, np.eye(4), tips, q0, movable=movable)
    held = ~movable & ~hand.coupled
    assert np.allclose(q[held], q0[held])
    assert not np.allclose(q[movable], q0[movable])
