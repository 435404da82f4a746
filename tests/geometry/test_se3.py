import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imengine_core.geometry.se3 import (
    R_from_quat_wxyz,
    inv_T,
    make_T,
    pose_error,
    quat_wxyz_from_R,
    rot_z,
    transform_points,
)


def _random_T(rng):
    return make_T(Rotation.random(random_state=rng.integers(1 << 30)).as_matrix(), rng.normal(size=3))


def test_inverse_composes_to_identity():
    rng = np.random.default_rng(0)
    for _ in range(10):
        T = _random_T(rng)
        np.testing.assert_allclose(T @ inv_T(T), np.eye(4), atol=1e-12)


def test_transform_points_matches_homogeneous_product():
    rng = np.random.default_rng(1)
    T = _random_T(rng)
    p = rng.normal(size=(7, 3))
    ph = np.c_[p, np.ones(7)] @ T.T
    np.testing.assert_allclose(transform_points(T, p), ph[:, :3], atol=1e-12)


def test_quaternion_round_trip_is_wxyz_with_positive_w():
    rng = np.random.default_rng(2)
    for _ in range(10):
        R = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        q = quat_wxyz_from_R(R)
        assert q[0] >= 0
        np.testing.assert_allclose(R_from_quat_wxyz(q), R, atol=1e-12)
    np.testing.assert_allclose(quat_wxyz_from_R(rot_z(np.pi / 2)), [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)],
                               atol=1e-12)


def test_pose_error_units():
    T_a = make_T(t=[0, 0, 0])
    T_b = make_T(rot_z(np.radians(10)), [0.003, 0.004, 0])
    dt, dr = pose_error(T_a, T_b)
    assert dt == pytest.approx(0.005)
    assert dr == pytest.approx(10.0)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        inv_T(np.eye(3))
    with pytest.raises(ValueError, match=r"\(\*, 3\)"):
        transform_points(np.eye(4), np.zeros((3, 2)))
