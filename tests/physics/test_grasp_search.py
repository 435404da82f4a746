import numpy as np
import pytest

import imengine_core
import imengine_core.assets.grasp  # noqa: F401  (registers the grasp objects)
from imengine_core.assets.registry import build_asset
from imengine_core.geometry.se3 import make_T
from imengine_core.physics.grasp_search import grasp_search
from imengine_core.physics.grasp_sim import GraspSimulator
from imengine_core.physics.grasp_types import GraspSearchConfig, GraspSearchResult, GraspTarget
from imengine_core.physics.pregrasp import collision_free_pregrasp, initial_mean, pregrasp_penetration
from imengine_core.robots.retarget import TIP_IDX, HandKeypoints, retarget
from imengine_core.robots.shadow_hand import load_shadow_hand


def side_grasp(hand, c_w, r, gap=0.005, th4=0.5, th3=0.6, palm_z=0.11):
    """Palm facing -x at ``gap`` from a cylinder of radius ``r`` around ``c_w``, fingers along +y, open.

    The cylinder's axis is ``palm_z`` [m] along the palm frame's z (the finger direction) from the
    wrist, opposite the proximal phalanges; the thumb is rotated into opposition.
    """
    y, z = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    R = np.stack([np.cross(y, z), y, z], 1)
    T = make_T(R, c_w - R @ np.array([0.011, -(0.011 + r + gap), palm_z]))
    q = np.zeros(hand.nq)
    q[hand.finger_joints.index("robot0:THJ4")] = th4
    q[hand.finger_joints.index("robot0:THJ3")] = th3
    return T, hand.couple(q)


@pytest.fixture(scope="module")
def setup(cache_dir):
    hand = load_shadow_hand()
    asset = build_asset("spray_bottle", None, cache_dir)
    return hand, GraspSimulator(hand, asset)


def target_for(hand, T, q):
    J = hand.keypoints_w(T, q)
    return GraspTarget(retarget(hand, HandKeypoints(J)), J[TIP_IDX])


def test_candidate_vector_dimension_and_clipping(setup):
    hand, sim = setup
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033)
    x = initial_mean(sim, target_for(hand, T, q), GraspSearchConfig())
    assert x.shape == (6 + 2 * hand.nq,) == (50,)
    bad = x.copy()
    bad[6 + hand.nq:] = -1.0  # opening everywhere: clipped to the closing direction
    xc, _, q_pre, q_post = sim.clip(bad)
    assert np.all(xc[6 + hand.nq:] * hand.closing_dir >= 0)
    assert np.all(xc[6 + hand.nq:][hand.closing_dir == 0] == 0)


def test_colliding_candidates_are_never_banked(setup):
    hand, sim = setup
    # The palm inside the bottle: every candidate around it penetrates.
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033, gap=-0.05)
    tgt = target_for(hand, T, q)
    cfg = GraspSearchConfig(n_envs=4, n_iters=2, sigma_pos=0.002, sigma_rot=0.01)
    # Search round the raw retarget (initial_mean would first make it collision-free).
    x0 = sim.vector(tgt.retarget.T_wr, tgt.retarget.q, np.zeros(hand.nq))
    res = grasp_search(sim, tgt, cfg, x0=x0)
    assert res.n_collision == res.n_candidates == 8
    assert res.banked == [] and res.best is None
    o = sim.rollout(x0, tgt, cfg)
    assert not o.C and not o.L and o.z_lift == 0.0 and not o.banked


def test_initial_mean_is_collision_free(setup):
    hand, sim = setup
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033, gap=-0.01)  # palm 1 cm into the bottle
    tgt = target_for(hand, T, q)
    cfg = GraspSearchConfig()
    assert pregrasp_penetration(sim, tgt.retarget.T_wr, tgt.retarget.q) > cfg.penetration_tol
    x, T_pre, q_pre, _ = sim.clip(initial_mean(sim, tgt, cfg))
    assert pregrasp_penetration(sim, T_pre, q_pre) <= cfg.penetration_tol


def test_reward_terms_follow_the_appendix(setup):
    hand, sim = setup
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033)
    tgt = target_for(hand, T, q)
    cfg = GraspSearchConfig()
    R, terms = sim.reward(True, False, tgt.retarget.T_wr, tgt.retarget.q, tgt.human_tips_w, np.zeros(5, bool),
                          np.full(5, np.inf), tgt, cfg)
    assert terms["r_pos"] == pytest.approx(1.0) and terms["r_ori"] == pytest.approx(1.0)
    assert terms["r_c"] == pytest.approx(-0.1) and "r_2D" not in terms
    expect = 0.30 + 0.5 * (0.02 + 0.02 + 0.10 * terms["r_dof"] + 0.10 * terms["r_3D"]) + 0.20 * -0.1
    assert R == pytest.approx(expect)


@pytest.mark.slow
def test_search_lifts_spray_bottle(setup):
    hand, sim = setup
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033)
    cfg = GraspSearchConfig(n_envs=16, n_iters=4, dq0=0.8)
    res = grasp_search(sim, target_for(hand, T, q), cfg)
    assert res.best is not None and res.best.z_lift >= 0.15
    assert res.best.C and res.best.L and res.best.K
    assert all(res.best.tip_touch[:3])  # thumb, index and middle fingertips on the bottle


def test_guarded_closing_brings_short_fingertips_onto_the_object(setup):
    hand, sim = setup
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033, gap=0.01)
    T, q = collision_free_pregrasp(sim, T, q, GraspSearchConfig().penetration_tol)
    assert pregrasp_penetration(sim, T, q) <= GraspSearchConfig().penetration_tol
    q_short = hand.couple(q + 0.1 * hand.closing_dir)  # a closing delta that stops short of the bottle
    touched, finals = {}, {}
    for rate in (0.0, 3.0):
        cfg = GraspSearchConfig(seek_rate=rate)
        pregrasp_penetration(sim, T, q)  # teleports the hand into the thread's data
        d = sim._data()
        sim.hand_chunk = cfg.chunk
        finals[rate] = sim._close(d, q, q_short, cfg)
        touched[rate] = int(sim._tips_touching(d, cfg.contact_dist).sum())
    assert np.allclose(finals[0.0], q_short)
    assert touched[3.0] >= 3 > touched[0.0]
    assert np.all(hand.closing_dir * (finals[3.0] - q_short) >= -1e-9)  # only ever closed further


def test_search_that_banks_nothing_restarts_once_from_the_plain_pre_grasp(setup, monkeypatch):
    import imengine_core.physics.grasp_search as gs

    hand, sim = setup
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033)
    J = hand.keypoints_w(T, q)
    tgt = GraspTarget(retarget(hand, HandKeypoints(J)), J[TIP_IDX], contacts_w=J[TIP_IDX],
                      contact_normals_w=np.tile([1.0, 0.0, 0.0], (5, 1)))
    runs = []

    def fake_search(sim_, target, cfg, rng, x0):
        runs.append(cfg.reach_aware)
        best = None if cfg.reach_aware else "banked"
        return GraspSearchResult(best=best, banked=[], n_candidates=10, n_collision=3, n_lift=4,
                                    n_lift_without_contacts=4, candidates_per_s=5.0)

    monkeypatch.setattr(gs, "_search", fake_search)
    monkeypatch.setattr(gs, "initial_mean", lambda *a: np.zeros(3))
    res = grasp_search(sim, tgt, GraspSearchConfig())
    assert runs == [True, False] and res.best == "banked"
    assert res.n_candidates == 20 and res.n_collision == 6 and res.candidates_per_s == pytest.approx(5.0)
    runs.clear()
    grasp_search(sim, tgt, GraspSearchConfig(reach_aware=False))  # nothing to fall back to
    assert runs == [False]
    runs.clear()
    grasp_search(sim, tgt, GraspSearchConfig(), x0=np.zeros(3))  # a given start is not replaced
    assert runs == [True]
