import numpy as np
import pytest

from imengine_core.geometry.camera import Camera, backproject, backproject_world, intrinsics_from_fovy
from imengine_core.geometry.se3 import make_T, rot_x


def test_intrinsics_from_fovy():
    K = intrinsics_from_fovy(50.0, 1200, 896)
    assert K[0, 2] == 600 and K[1, 2] == 448
    assert np.degrees(2 * np.arctan(448 / K[1, 1])) == pytest.approx(50.0)


def test_project_then_backproject_round_trips():
    rng = np.random.default_rng(0)
    K = intrinsics_from_fovy(50.0, 320, 240)
    T_cw = make_T(rot_x(0.3), [0.1, -0.2, 1.5])
    cam = Camera(K, T_cw, 320, 240)
    p_w = rng.uniform(-0.2, 0.2, size=(50, 3))
    uv, z = cam.project(p_w)
    depth = np.zeros((240, 320))
    cols, rows = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    depth[rows, cols] = z
    # A point at a pixel centre back-projects exactly; elsewhere within half a pixel.
    p_back = backproject_world(depth, cam)
    d = np.linalg.norm(p_back[:, None] - p_w[None], axis=2).min(axis=1)
    assert d.max() < 0.5 * z.max() / K[0, 0] * 1.5


def test_backproject_pixel_centre_convention():
    K = np.array([[100.0, 0, 50.0], [0, 100.0, 40.0], [0, 0, 1]])
    depth = np.zeros((80, 100))
    depth[40, 50] = 2.0  # centre (50.5, 40.5)
    p = backproject(depth, K)
    np.testing.assert_allclose(p, [[0.5 * 2 / 100, 0.5 * 2 / 100, 2.0]])


def test_camera_dict_round_trip():
    cam = Camera(intrinsics_from_fovy(50, 64, 48), make_T(rot_x(1.0), [1, 2, 3]), 64, 48)
    back = Camera.from_dict(cam.to_dict())
    np.testing.assert_allclose(back.K, cam.K)
    np.testing.assert_allclose(back.T_wc, cam.T_wc)
    assert back.fovy_deg == pytest.approx(50)


def test_backproject_rejects_bad_shapes():
    with pytest.raises(ValueError, match="depth must have shape"):
        backproject(np.zeros(5), np.eye(3))
    with pytest.raises(ValueError, match="mask shape"):
        backproject(np.ones((4, 4)), np.eye(3), mask=np.ones((3, 3), bool))
