import numpy as np
import pytest

from imengine_core.assets import hand as H


def test_hand_has_21_joints_and_adult_length():
    pose = H.forward_kinematics(np.zeros(H.N_DOF))
    assert pose.joints.shape == (21, 3)
    assert 0.175 <= H.hand_length(pose.joints) <= 0.195
    L = H.bone_lengths(pose.joints).reshape(5, 4)
    assert np.all(L[1:, 1:] > 0.015) and np.all(L[1:, 1:] < 0.05)  # phalanges 1.5-5 cm
    assert np.all(L[1:, 0] > 0.07) and np.all(L[1:, 0] < 0.10)  # wrist to knuckles


def test_hand_bone_lengths_do_not_change_with_pose():
    rng = np.random.default_rng(1)
    th = rng.uniform(H.LIMITS[:, 0], H.LIMITS[:, 1])
    a = H.bone_lengths(H.forward_kinematics(np.zeros(H.N_DOF)).joints)
    b = H.bone_lengths(H.forward_kinematics(th).joints)
    bones = np.r_[1:4, 5:8, 9:12, 13:16, 17:20]
    np.testing.assert_allclose(a[bones], b[bones], atol=1e-9)


def test_hand_joint_limits_enforced():
    th = np.zeros(H.N_DOF)
    th[6] = np.radians(130.0)  # index PIP beyond 110 deg
    with pytest.raises(H.JointLimitError, match="index_flex1"):
        H.forward_kinematics(th)
    c = H.clamp_to_limits(th)
    assert c[6] == pytest.approx(np.radians(110.0))
    H.check_limits(c)


def test_hand_flexion_curls_towards_palm():
    th = np.zeros(H.N_DOF)
    th[4:8] = np.radians([60.0, 0.0, 60.0, 30.0])  # index
    tip = H.forward_kinematics(th).joints[8]
    assert tip[2] < -0.02  # the palm faces -z


def test_hand_surface_labels_and_pads():
    model = H.HandModel(np.zeros(H.N_DOF), np.eye(4))
    s = model.surface
    assert set(np.unique(s.labels)) == {0, 1, 2, 3, 4, 5}
    assert len(s.labels) == len(s.mesh.vertices)
    a, b, r = model.capsules()
    pads = H.fingertip_pads(model.pose)
    # Pads lie on the skin: zero signed distance to the capsule union.
    assert np.abs(H.capsule_signed_distance(pads, a, b, r)).max() < 1e-6
