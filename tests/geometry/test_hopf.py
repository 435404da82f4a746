import numpy as np

from imengine_core.geometry.hopf import covering_radius, geodesic_distances, hopf_grid, sphere_points


def test_grid_has_48_proper_rotations():
    R = hopf_grid()
    assert R.shape == (48, 3, 3)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-10)
    assert np.allclose(np.linalg.det(R), 1.0)


def test_grid_is_well_spread():
    R = hopf_grid()
    d = np.degrees(geodesic_distances(R, R))
    np.fill_diagonal(d, np.inf)
    nn = d.min(axis=1)
    assert nn.min() > 40.0  # no two templates nearly duplicate
    assert nn.max() < 60.0
    # 48 balls of radius r cover SO(3) only if 48 (r - sin r) / pi >= 1, i.e. r >= 42.4 deg.
    assert np.degrees(covering_radius(R)) < 60.0


def test_base_points_and_fibres():
    s = sphere_points(6)
    assert np.allclose(np.linalg.norm(s, axis=1), 1.0)
    R = hopf_grid(6, 8)
    # Each group of 8 shares one base point R e_z, i.e. rotations about a common axis.
    z = R[:, :, 2].reshape(6, 8, 3)
    assert np.allclose(z, s[:, None, :], atol=1e-10)
    fib = sphere_points(20)
    assert fib.shape == (20, 3) and np.allclose(np.linalg.norm(fib, axis=1), 1.0)
    d = np.degrees(geodesic_distances(hopf_grid(20, 12), hopf_grid(20, 12)))
    np.fill_diagonal(d, np.inf)
    assert d.min() > 1.0
