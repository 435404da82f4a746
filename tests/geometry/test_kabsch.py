import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imengine_core.geometry.kabsch import kabsch
from imengine_core.geometry.se3 import make_T, pose_error, transform_points


@pytest.fixture()
def rng():
    return np.random.default_rng(3)


def test_recovers_known_transform_exactly(rng):
    A = rng.normal(size=(50, 3)) * 0.1
    T = make_T(Rotation.random(random_state=1).as_matrix(), [0.3, -0.2, 0.5])
    fit = kabsch(A, transform_points(T, A))
    dt, dr = pose_error(fit.T, T)
    assert dt < 1e-12 and dr < 1e-5
    assert fit.rmse < 1e-12


def test_weighted_ignores_zero_weight_outliers(rng):
    A = rng.normal(size=(40, 3))
    T = make_T(Rotation.random(random_state=2).as_matrix(), [1.0, 2.0, 3.0])
    B = transform_points(T, A)
    B[:5] += rng.normal(size=(5, 3))
    w = np.ones(40)
    w[:5] = 0.0
    dt, dr = pose_error(kabsch(A, B, w).T, T)
    assert dt < 1e-9 and dr < 1e-5
    assert pose_error(kabsch(A, B).T, T)[0] > 1e-3  # unweighted is pulled away


def test_never_returns_reflection(rng):
    # Planar input: the SVD has a zero singular value and det(VU^T) may be -1.
    A = np.c_[rng.normal(size=(30, 2)), np.zeros(30)]
    T = make_T(Rotation.random(random_state=4).as_matrix(), [0.1, 0.0, 0.0])
    fit = kabsch(A, transform_points(T, A))
    assert np.isclose(np.linalg.det(fit.R), 1.0)
    assert pose_error(fit.T, T)[1] < 1e-5
    # Mirrored target: the best proper rotation, not the reflection.
    A = rng.normal(size=(30, 3))
    B = A * np.array([-1.0, 1.0, 1.0])
    fit = kabsch(A, B)
    assert np.isclose(np.linalg.det(fit.R), 1.0)
    assert np.allclose(fit.R @ fit.R.T, np.eye(3))
    assert fit.rmse > 0.1


def test_bad_input_raises():
    with pytest.raises(ValueError, match="shape"):
        kabsch(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="at least 3"):
        kabsch(np.zeros((2, 3)), np.zeros((2, 3)))
