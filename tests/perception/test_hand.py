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


def test_refine_robust_to_cloud_outliers():
    """Depth bleeding at the silhouette: 15 % of the cloud 2-4 cm behind the hand. The robust
    Chamfer kernel keeps the fit on the bulk; the plain squared Chamfer is pulled off."""
    from imengine_core.perception.hand_refine import RefineConfig

    th = np.zeros(H.N_DOF)
    th[4:8] = np.radians([30.0, 0.0, 40.0, 20.0])
    V = H.HandModel(th, np.eye(4)).surface.mesh.vertices
    vis = V[V[:, 2] > -0.002]
    T_true = make_T(rot_axis_angle(np.array([0.0, 1.0, 0.0]), 0.3), [0.1, 0.05, 0.3])
    rng = np.random.default_rng(1)
    cloud = transform_points(T_true, vis) + rng.normal(0, 0.001, size=vis.shape)
    k = rng.random(len(cloud)) < 0.15
    cloud[k] += np.array([0.0, 0.0, 1.0]) * rng.uniform(0.02, 0.04, size=(k.sum(), 1))
    T_init = make_T(np.eye(3), [0.0, 0.0, 0.02]) @ T_true
    robust = refine_hand(vis, V, cloud, None, T_init)
    plain = refine_hand(vis, V, cloud, None, T_init, RefineConfig(robust_scale=None))
    dt_r, _ = pose_error(robust.T_delta, T_true)
    dt_p, _ = pose_error(plain.T_delta, T_true)
    assert dt_r < 0.003, dt_r
    assert dt_p > dt_r


def test_ground_hand_recovers_weak_perspective_depth():
    """A hand estimate slid 5 cm along its viewing ray (HaMeR's wrong metric depth), rolled by 8 deg:
    the multi-start grounding finds the hand again from the cloud of its visible surface."""
    from imengine_core.geometry.camera import Camera, intrinsics_from_fovy
    from imengine_core.perception.grasp import _slid, ground_hand, visible_vertices
    from imengine_core.perception.hand import HandEstimate

    th = np.zeros(H.N_DOF)
    th[4:8] = np.radians([30.0, 0.0, 40.0, 20.0])
    th[8:12] = np.radians([40.0, 0.0, 30.0, 20.0])
    W, Hh = 320, 240
    cam = Camera(intrinsics_from_fovy(50.0, W, Hh), np.eye(4), W, Hh)  # world = camera frame
    T_ch = make_T(rot_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi), [-0.05, 0.0, 0.45])  # palm away from the camera
    true = H.HandModel(th, T_ch)
    s = true.surface
    est_true = HandEstimate(true.joints, s.mesh.vertices, s.labels, th, T_ch)
    uv = (s.mesh.vertices @ cam.K.T)[:, :2] / s.mesh.vertices[:, 2:3]
    mask = np.zeros((Hh, W), bool)
    px = np.clip(uv.astype(int), 0, [W - 1, Hh - 1])
    mask[px[:, 1], px[:, 0]] = True
    import cv2
    mask = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    vis = visible_vertices(est_true, mask, cam.K)
    rng = np.random.default_rng(0)
    cloud = s.mesh.vertices[vis] + rng.normal(0, 0.001, size=(vis.sum(), 3))
    # The estimate: rolled about the optical axis and 5 cm too far along its ray.
    R = rot_axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(8.0))
    c = true.joints.mean(0)
    T_err = make_T(R, c - R @ c)
    wrong = H.HandModel(th, T_err @ T_ch)
    ws = wrong.surface
    est = _slid(HandEstimate(wrong.joints, ws.mesh.vertices, ws.labels, th, T_err @ T_ch), 1.0 + 0.05 / c[2])
    sdf = ObjectSDF(_box_asset((0.02, 0.02, 0.02)), make_T(np.eye(3), [0.3, 0.3, 1.0]))  # far away: no contacts
    res = ground_hand(est, mask, cloud, cam, sdf)
    J = transform_points(res.T_delta, est.joints_c)
    assert np.linalg.norm(J - true.joints, axis=1).mean() < 0.006
