import numpy as np
import pytest

import imengine_core  # noqa: F401
from imengine_core.geometry.se3 import make_T, rot_x, rot_z
from imengine_core.trajectory.retarget import HandKeypoints, retarget
from imengine_core.trajectory.shadow_hand import load_shadow_hand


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
