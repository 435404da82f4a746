"""The ``ours-nodesc`` ablation: ``ours`` with the described contact regions switched off."""

import numpy as np
import pytest

import imengine_core
import imengine_core.assets.grasp  # noqa: F401  (registers the grasp objects)
from imengine_core.assets.registry import build_asset
from imengine_core.geometry.se3 import make_T
from imengine_core.physics import grasp_pipeline as gp
from imengine_core.physics.grasp_pipeline import predicted_contacts, validate_grasp
from imengine_core.robots.retarget import TIP_IDX, RetargetResult


@pytest.fixture(scope="module")
def sprayer(cache_dir):
    asset = build_asset("trigger_sprayer", None, cache_dir)
    T_wo = make_T(asset.rest_rotation, np.array([0.1, -0.05, 0.0]))
    trig = asset.annotations.regions["trigger"]
    # The index 3 cm above the trigger's centre, nearer the sprayer head than the trigger (within
    # SNAP_MAX of it); the thumb round the neck; the others 1.5 cm out from the trigger.
    c_o = trig.center + np.array([0.015, 0.0, 0.0])
    tips_o = np.stack([asset.annotations.regions["neck_grip"].center + np.array([0.0, 0.05, 0.0]),
                       trig.center + np.array([0.0, 0.0, 0.03])] + [c_o] * 3)
    return asset, T_wo, tips_o @ T_wo[:3, :3].T + T_wo[:3, 3]


def test_switching_described_contacts_off_leaves_every_finger_at_its_nearest_surface_point(sprayer):
    asset, T_wo, tips_w = sprayer

    def to_o(p):
        return (p - T_wo[:3, 3]) @ T_wo[:3, :3]

    trig = asset.annotations.regions["trigger"]
    c_desc, n_desc = predicted_contacts(asset, T_wo, tips_w, "trigger_sprayer")
    c_off, n_off = predicted_contacts(asset, T_wo, tips_w, "trigger_sprayer", described_contacts=False)
    c_geo, n_geo = predicted_contacts(asset, T_wo, tips_w, None)
    assert trig.distance(to_o(c_desc[1]))[0] <= 0.001  # on: the index is snapped onto the trigger
    assert np.allclose(c_off, c_geo) and np.allclose(n_off, n_geo)  # off: geometry only
    assert np.linalg.norm(c_off[1] - c_desc[1]) > 0.002  # ... which is not the trigger point
    assert trig.distance(to_o(c_off[1]))[0] > 0.001


def test_ours_nodesc_hands_the_search_the_undescribed_contact_targets(sprayer, monkeypatch):
    """``validate_grasp(..., "ours-nodesc")`` runs the search of ``ours`` on contact targets without
    the described regions; ``ours`` gets the snapped ones. Same retarget, same search otherwise."""
    asset, T_wo, tips_w = sprayer
    seen = {}
    J = np.zeros((21, 3))
    J[TIP_IDX] = tips_w
    ret = RetargetResult(np.eye(4), np.zeros(3), J, np.zeros(21), np.zeros(5), 0.0)
    monkeypatch.setattr(gp, "retarget", lambda hand, kp: ret)
    monkeypatch.setattr(gp, "forearm_clear_retarget", lambda sim, r, tol: (r, 0.0))

    def fake_search(sim, target, cfg, rng=None):
        seen.setdefault("targets", []).append(target)
        return gp._summarize([], 1.0)

    monkeypatch.setattr(gp, "grasp_search", fake_search)
    v_on = validate_grasp(None, asset, T_wo, J, "ours", sim=object(), category="trigger_sprayer")
    v_off = validate_grasp(None, asset, T_wo, J, "ours-nodesc", sim=object(), category="trigger_sprayer")
    assert v_on.method == "ours" and v_off.method == "ours-nodesc"
    t_on, t_off = seen["targets"]
    c_desc, _ = predicted_contacts(asset, T_wo, tips_w, "trigger_sprayer")
    c_geo, _ = predicted_contacts(asset, T_wo, tips_w, None)
    assert np.allclose(t_on.contacts_w, c_desc)
    assert np.allclose(t_off.contacts_w, c_geo)
    assert not np.allclose(t_on.contacts_w[1], t_off.contacts_w[1])  # the index target moved off the trigger
    assert np.allclose(t_on.human_tips_w, t_off.human_tips_w) and t_on.retarget is t_off.retarget
