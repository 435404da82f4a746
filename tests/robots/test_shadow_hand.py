import numpy as np
import pytest

import imengine_core  # noqa: F401  (sets MUJOCO_GL before mujoco)
from imengine_core.robots.shadow_hand import load_shadow_hand


@pytest.fixture(scope="module")
def hand():
    return load_shadow_hand()


def test_model_counts_and_limits(hand):
    assert "gymnasium-robotics" in hand.source
    assert hand.model.njnt == 24 and hand.model.nu == 20
    assert hand.nq == 22 and len(hand.actuated_joints) == 20
    assert hand.model.nmocap == 1  # floating wrist
    assert np.all(hand.q_upper > hand.q_lower)
    i = hand.finger_joints.index("robot0:FFJ2")
    assert hand.q_lower[i] == pytest.approx(0.0) and hand.q_upper[i] == pytest.approx(1.571)
    # only hand bodies remain (the gym env's floor and targets are gone)
    names = [hand.model.body(b).name for b in range(1, hand.model.nbody)]
    assert all(n.startswith("robot0:") for n in names)


def test_closing_directions_and_coupling(hand):
    d = dict(zip([n[7:] for n in hand.finger_joints], hand.closing_dir, strict=True))
    assert d["FFJ2"] == 1 and d["FFJ1"] == 1 and d["FFJ3"] == 0  # flexion closes, abduction does not
    assert hand.coupled.sum() == 4
    q = hand.couple(np.full(hand.nq, 0.5))
    assert np.all(q[hand.coupled] > 0.5)  # distal follows middle joint by the tendon ratio


def test_keypoints_shape_and_flexion_moves_tip(hand):
    q0 = np.zeros(hand.nq)
    k0 = hand.keypoints_r(q0)
    assert k0.shape == (21, 3)
    q1 = q0.copy()
    q1[hand.finger_joints.index("robot0:FFJ2")] = 1.0
    k1 = hand.keypoints_r(q1)
    assert np.linalg.norm(k1[8] - k0[8]) > 0.05  # index tip moves
    assert np.allclose(k1[12], k0[12])  # middle tip does not
