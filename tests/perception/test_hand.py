import numpy as np
import pytest
import trimesh

from imengine_core.assets import hand as H
from imengine_core.assets.asset import Annotations, Asset, VisualPart
from imengine_core.evaluation.hoi_metrics import hoi_metrics
from imengine_core.geometry.se3 import make_T, pose_error, rot_axis_angle, transform_points
from imengine_core.perception.hand_refine import ObjectSDF, refine_hand


def _box_asset(extents=(0.1, 0.1, 0.1)) -> Asset:
    m = trimesh.creation.box(extents=extents)
    return Asset("box", {}, "box", [VisualPart(m)], [m], 1.0, Annotations(), np.eye(3))


def test_hand_refine_recovers_known_T_delta():
    th = np.zeros(H.N_DOF)
    th[4:8] = np.radians([30.0, 0.0, 40.0, 20.0])
    model = H.HandModel(th, np.eye(4))
    V = model.surface.mesh.vertices
    vis = V[V[:, 2] > -0.002]  # the back of the hand, as a camera above would see it
    axis = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    T_true = make_T(rot_axis_angle(axis, 0.4), [0.1, 0.05, 0.3])
    rng = np.random.default_rng(0)
    cloud = transform_points(T_true, vis) + rng.normal(0, 0.001, size=vis.shape)
    T_init = make_T(rot_axis_angle(np.array([1.0, 0, 0]), np.radians(10)), [0.0, 0.0, 0.04]) @ T_true
    res = refine_hand(vis, V, cloud, None, T_init)
    dt, dr = pose_error(res.T_delta, T_true)
    assert dt < 0.005 and dr < 3.0


def test_hoi_metrics_on_capsule_in_box():
    asset = _box_asset()
    sdf = ObjectSDF(asset, np.eye(4))
    r, d = 0.01, 0.005  # a finger capsule pointing down, its tip 5 mm into the top face (z = 0.05)
    a = np.array([[0.0, 0.0, 0.05 - d + r + 0.04]])
    b = np.array([[0.0, 0.0, 0.05 - d + r]])
    rad = np.array([r])
    mesh = H._capsule_mesh(a[0], b[0], r, (24, 12))
    m = hoi_metrics(mesh.vertices, (a, b, rad), sdf, voxel=0.0005)
    assert m.pdm_max_cm == pytest.approx(0.5, abs=0.02)
    cap = np.pi * d**2 * (3 * r - d) / 3 * 1e6  # spherical cap [cm^3]
    assert m.pv_cm3 == pytest.approx(cap, rel=0.1)
    assert 0.0 < m.cr_percent <= 60.0  # the tip hemisphere and the sunk cylinder rows
    far = hoi_metrics(mesh.vertices + [0, 0, 0.1], (a + [0, 0, 0.1], b + [0, 0, 0.1], rad), sdf)
    assert far.pdm_max_cm == 0.0 and far.pv_cm3 == 0.0 and far.cr_percent == 0.0 and far.dd_cm > 9.0
