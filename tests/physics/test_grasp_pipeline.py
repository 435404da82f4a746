import dataclasses

import numpy as np
import pytest
import trimesh

import imengine_core
import imengine_core.assets.grasp  # noqa: F401  (registers the grasp objects)
from imengine_core.assets.registry import build_asset
from imengine_core.evaluation.functional import functional_check
from imengine_core.geometry.se3 import make_T
from imengine_core.physics.grasp_pipeline import (
    contact_counts,
    geometric_candidates,
    predicted_contacts,
    validate_grasp,
)
from imengine_core.physics.grasp_sim import GraspSimulator
from imengine_core.physics.grasp_types import GraspSearchConfig
from imengine_core.physics.pregrasp import pregrasp_penetration
from imengine_core.robots.shadow_hand import load_shadow_hand

from .test_grasp_search import side_grasp


@pytest.fixture(scope="module")
def setup(cache_dir):
    hand = load_shadow_hand()
    asset = build_asset("spray_bottle", None, cache_dir)
    T_wo = make_T(asset.rest_rotation, np.zeros(3))
    return hand, asset, T_wo, GraspSimulator(hand, asset, T_wo)


def test_unknown_method_and_missing_joints_are_errors(setup):
    hand, asset, T_wo, sim = setup
    with pytest.raises(ValueError, match="method"):
        validate_grasp(hand, asset, T_wo, np.zeros((21, 3)), "teleport", sim=sim)
    with pytest.raises(ValueError, match="joints_w"):
        validate_grasp(hand, asset, T_wo, None, "direct", sim=sim)


def test_direct_is_one_rollout_of_the_retarget(setup):
    hand, asset, T_wo, sim = setup
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033)
    v = validate_grasp(hand, asset, T_wo, hand.keypoints_w(T, q), "direct", GraspSearchConfig(dq0=0.8), sim=sim)
    assert v.search.n_candidates == 1 and v.retarget is not None
    assert v.retarget.tip_errors.max() < 1e-3
    if v.best is not None:  # banked: lifted with thumb, index and middle fingertips on the bottle
        assert v.best.z_lift >= 0.15 and all(v.best.tip_touch[:3])
        assert contact_counts(v.best).sum() == len(v.best.contact_finger)
        assert functional_check("spray_bottle", asset, v.best).category == "spray_bottle"


def test_geometric_candidates_face_the_object(setup):
    hand, asset, T_wo, sim = setup
    X = geometric_candidates(sim, asset, T_wo, 12, np.random.default_rng(0))
    assert X.shape == (12, 6 + 2 * hand.nq)
    c = T_wo[:3, 3] + np.array([0, 0, 0.5 * asset.bounds[1, 2]])
    for x in X:
        _, T_wr, q_pre, q_post = sim.clip(x)
        palm = T_wr[:3, :3] @ np.array([0.0, -0.01, 0.07]) + T_wr[:3, 3]
        to_obj = c - palm
        to_obj[2] = 0.0 if abs(T_wr[2, 1]) < 0.9 else to_obj[2]  # side grasps: horizontal direction
        # The palm's closing side (-y of the palm frame) points at the object.
        assert -T_wr[:3, 1] @ to_obj > 0
        assert np.all((q_post - q_pre) * hand.closing_dir >= -1e-9)
    pens = [pregrasp_penetration(sim, *sim.clip(x)[1:3]) for x in X]
    assert np.median(pens) < 0.01  # sampled outside the bounding radius: mostly free


def test_geometric_method_counts_all_candidates(setup):
    hand, asset, T_wo, sim = setup
    v = validate_grasp(hand, asset, T_wo, None, "geometric", GraspSearchConfig(n_envs=4, n_iters=1), sim=sim)
    assert v.method == "geometric" and v.retarget is None
    assert v.search.n_candidates == 4 and v.search.candidates_per_s > 0
    assert all(o.banked for o in v.search.banked)


def test_predicted_contacts_lie_on_the_surface_and_on_the_described_region(cache_dir):
    asset = build_asset("trigger_sprayer", None, cache_dir)
    T_wo = make_T(asset.rest_rotation, np.array([0.1, -0.05, 0.0]))
    trig = asset.annotations.regions["trigger"]
    # Fingertips 1.5 cm off the object: outward from the trigger centre along +x, others round the neck.
    c_o = trig.center + np.array([0.015, 0.0, 0.0])
    tips_o = np.stack([asset.annotations.regions["neck_grip"].center + np.array([0.0, 0.05, 0.0])] + [c_o] * 4)
    tips_w = tips_o @ T_wo[:3, :3].T + T_wo[:3, 3]
    c_geo, _ = predicted_contacts(asset, T_wo, tips_w, None)
    c_fun, n_fun = predicted_contacts(asset, T_wo, tips_w, "trigger_sprayer")

    def to_o(p):
        return (p - T_wo[:3, 3]) @ T_wo[:3, :3]

    assert trig.distance(to_o(c_fun[1]))[0] <= 0.001  # the index is put on the trigger
    assert np.allclose(c_fun[[0, 2, 3, 4]], c_geo[[0, 2, 3, 4]])  # the other fingers: nearest surface point
    assert np.allclose(np.linalg.norm(n_fun, axis=1), 1.0)
    mesh = trimesh.util.concatenate([p.mesh for p in asset.visual])
    _, dist, _ = trimesh.proximity.closest_point(mesh, to_o(np.concatenate([c_geo, c_fun])))
    assert dist.max() < 1e-6  # surface samples: on the object, not somewhere in between


def test_spray_bottle_fingers_other_than_the_index_are_put_on_the_body(setup):
    """"Grasping the bottle": thumb, middle, ring and little fingertips nearest the collar get contact
    targets on the body (within SNAP_MAX) instead; the index goes on the pump button."""
    from imengine_core.assets.grasp.spray_bottle import PARTS
    from imengine_core.physics.grasp_pipeline import SNAP_MAX

    hand, asset, T_wo, sim = setup
    ann = asset.annotations
    collar = asset.visual[PARTS.index("collar")].mesh
    (x0, _, z_lo), (x1, _, z_hi) = collar.bounds
    r_collar = 0.5 * (x1 - x0)
    # Fingertips 5 mm outside the collar near its top, spread round it; the index above the button.
    phi = np.radians([-60.0, 0.0, 30.0, 60.0, 90.0])
    tips_o = np.stack([np.cos(phi) * (r_collar + 0.005), np.sin(phi) * (r_collar + 0.005),
                       np.full(5, z_hi - 0.004)], axis=1)
    tips_o[1] = ann.points["button_center"] + np.array([0.0, 0.0, 0.015])
    c_geo, _ = predicted_contacts(asset, T_wo, tips_o, None)
    c_fun, _ = predicted_contacts(asset, T_wo, tips_o, "spray_bottle")
    assert ann.regions["pump_button"].distance(c_fun[1])[0] <= 0.001
    for f in (0, 2, 3, 4):
        assert c_geo[f][2] > z_lo + 0.004  # nearest surface point: on the collar
        assert c_fun[f][2] < c_geo[f][2] - 0.003  # the described target: lower, on the body
        assert ann.regions["body"].distance(c_fun[f])[0] <= 0.001
        assert np.linalg.norm(c_fun[f] - tips_o[f]) <= SNAP_MAX


def test_forearm_clear_retarget_tilts_a_forearm_out_of_the_table(setup):
    """A retarget with the fingers rising 50 deg to the bottle's top puts the rigid robot forearm
    through the table; it is tilted about the palm until the forearm clears, the point where the
    fingers close staying put. A level retarget is returned unchanged."""
    from scipy.spatial.transform import Rotation

    from imengine_core.physics.grasp_pipeline import forearm_clear_retarget
    from imengine_core.physics.pregrasp import PALM_PIVOT_R, _penetrating_fingers
    from imengine_core.robots.retarget import RetargetResult

    hand, asset, T_wo, sim = setup
    tol = GraspSearchConfig().penetration_tol
    T, q = side_grasp(hand, np.array([0.0, 0.0, 0.12]), 0.033)
    level = RetargetResult(T, q, np.zeros((21, 3)), np.zeros(21), np.zeros(5), 0.0)
    same, tilt0 = forearm_clear_retarget(sim, level, tol)
    assert tilt0 == 0.0 and same is level

    def pivot(T_):
        return T_[:3, :3] @ PALM_PIVOT_R + T_[:3, 3]

    # Fingers (palm frame +z) rising 50 deg: rotate about the horizontal axis across them, about the pivot.
    axis = np.cross(T[:3, 2], [0.0, 0.0, 1.0])
    R = Rotation.from_rotvec(np.radians(50.0) * axis / np.linalg.norm(axis)).as_matrix()
    if (R @ T[:3, 2])[2] < 0:
        R = R.T
    T_up = T.copy()
    T_up[:3, :3] = R @ T[:3, :3]
    T_up[:3, 3] = R @ (T[:3, 3] - pivot(T)) + pivot(T)
    pregrasp_penetration(sim, T_up, q)
    assert _penetrating_fingers(sim, sim._data(), tol, fingers_in_table=True)[1]  # forearm in the table
    out, tilt = forearm_clear_retarget(sim, dataclasses.replace(level, T_wr=T_up), tol)
    assert 0.0 < tilt <= np.radians(50.0)
    pregrasp_penetration(sim, out.T_wr, q)
    assert not _penetrating_fingers(sim, sim._data(), tol, fingers_in_table=True)[1]
    assert np.allclose(pivot(out.T_wr), pivot(T_up), atol=1e-9)
    assert np.array_equal(out.q, q)
