"""Goal assets and relations: mug on tree, plate in rack (two racks), hanger on wall hooks."""

from __future__ import annotations

import numpy as np
import pytest

import imengine_core  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from imengine_core.assets.fixtures import Wall
from imengine_core.assets.registry import build_asset, get_generator
from imengine_core.assets.relations import get_relation
from imengine_core.evaluation.relations import RelationState, check_relation
from imengine_core.geometry.se3 import make_T, rot_z
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.sim.settle import settle

CASES = [  # (relation, target kind, anchor kind)
    ("mug_on_tree", "mug", "mug_tree"),
    ("plate_in_rack", "plate", "dish_rack_1"),
    ("plate_in_rack", "plate", "dish_rack_2"),
    ("hanger_on_hooks", "clothes_hanger", "wall_hooks"),
]
MAX_DRIFT_M, MAX_DRIFT_DEG, MAX_PEN_M = 5e-3, 3.0, 1e-3


@pytest.fixture(scope="module")
def assets(cache_dir):
    kinds = {k for _, t, a in CASES for k in (t, a)}
    return {k: build_asset(k, cache_dir=cache_dir) for k in kinds}


def _scene(rel, target, anchor):
    T_wa = rel.place_anchor(anchor)
    layout = SceneLayout(
        [SceneObject("anchor", anchor, T_wa, fixed=True), SceneObject("target", target, np.eye(4))],
        wall=Wall() if rel.needs_wall else None,
    )
    return compile_scene(layout), T_wa


@pytest.fixture(scope="module")
def scenes(assets):
    out = {}
    for name, t, a in CASES:
        rel = get_relation(name)
        out[(name, a)] = (rel, *_scene(rel, assets[t], assets[a]))
    return out


def _check(name, target, anchor, T_wo, T_wa, touching):
    return check_relation(name, target, anchor, RelationState(T_wo, T_wa, frozenset(touching)))


def test_kinds_and_relations_registered():
    for name, t, a in CASES:
        rel = get_relation(name)
        assert t in rel.target_kinds and a in rel.anchor_kinds
        assert get_generator(t).role == "goal_target" and get_generator(a).role == "goal_anchor"
    assert get_relation("hanger_on_hooks").needs_wall and not get_relation("mug_on_tree").needs_wall


def test_annotations_and_appearance(assets):
    mug, plate, hanger = assets["mug"], assets["plate"], assets["clothes_hanger"]
    assert mug.visual[0].texture is not None and plate.visual[0].texture is None  # striped vs plain
    assert np.allclose(mug.annotations.axes["handle_axis"], [0, 1, 0])
    assert 0.18 < 2 * plate.annotations.scalars["rim_radius"] < 0.27
    assert hanger.annotations.scalars["hook_radius"] > 0
    for a in assets.values():
        assert 0.04 < a.mass < 2.0 and len(a.collision) >= 1
        ext = a.bounds[1] - a.bounds[0]
        assert ext.max() < 0.6 and ext.min() > 0.004


@pytest.mark.parametrize("name,t,a", CASES)
def test_sampled_goals_settle_and_satisfy(assets, scenes, name, t, a):
    rel, scene, T_wa = scenes[(name, a)]
    target, anchor = assets[t], assets[a]
    for seed in range(3):
        T = rel.sample_goal(target, anchor, T_wa, np.random.default_rng(seed))
        r = settle(scene, "target", T, 2.0)
        assert r.initial_penetration < MAX_PEN_M, (seed, r.initial_penetration)
        assert r.translation_drift < MAX_DRIFT_M and r.rotation_drift < MAX_DRIFT_DEG, (seed, r)
        res = _check(name, target, anchor, r.T_end, T_wa, r.touching)
        assert res.ok, (seed, res)


@pytest.mark.parametrize("name,t,a", CASES)
def test_perturbed_goals_fail(assets, scenes, name, t, a):
    rel, scene, T_wa = scenes[(name, a)]
    target, anchor = assets[t], assets[a]
    T = rel.sample_goal(target, anchor, T_wa, np.random.default_rng(7))
    com = T[:3, :3] @ target.annotations.points["com"] + T[:3, 3]
    lowered = make_T(None, [0, 0, -0.05]) @ T
    turned = make_T(None, com) @ make_T(rot_z(np.pi / 2)) @ make_T(None, -com) @ T
    for bad in (lowered, turned):
        # Geometrically wrong even if it still touched the anchor ...
        assert not _check(name, target, anchor, bad, T_wa, {"anchor"}).ok
        # ... and physics does not carry it back into the relation.
        r = settle(scene, "target", bad, 1.0)
        assert not _check(name, target, anchor, r.T_end, T_wa, r.touching).ok


@pytest.mark.parametrize("kind", ["mug", "plate", "clothes_hanger"])
def test_rest_pose_is_stable_on_table(assets, kind):
    a = assets[kind]
    R = a.rest_rotation
    zmin = min((h.vertices @ R.T)[:, 2].min() for h in a.collision)
    T = make_T(R, [0.0, 0.0, 2e-4 - zmin])
    scene = compile_scene(SceneLayout([SceneObject("target", a, T)]))
    r = settle(scene, "target", T, 2.0)
    assert r.initial_penetration < MAX_PEN_M
    assert r.translation_drift < MAX_DRIFT_M and r.rotation_drift < MAX_DRIFT_DEG, r
    assert r.touching == frozenset({"table"})


@pytest.mark.parametrize("name,t,a", CASES)
def test_random_params_give_valid_relations(cache_dir, name, t, a):
    rel = get_relation(name)
    for seed in range(2):
        rng = np.random.default_rng(100 + seed)
        target = build_asset(t, get_generator(t).params_model.sample(rng), cache_dir=cache_dir)
        anchor = build_asset(a, get_generator(a).params_model.sample(rng), cache_dir=cache_dir)
        scene, T_wa = _scene(rel, target, anchor)
        T = rel.sample_goal(target, anchor, T_wa, rng)
        r = settle(scene, "target", T, 2.0)
        assert r.initial_penetration < MAX_PEN_M, (seed, r.initial_penetration)
        assert r.translation_drift < MAX_DRIFT_M and r.rotation_drift < MAX_DRIFT_DEG, (seed, r)
        assert _check(name, target, anchor, r.T_end, T_wa, r.touching).ok, seed
