"""Scene layout from manifest scenes: deterministic, resting, clear of the anchor, in view."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import Field

import imengine_core  # noqa: F401
from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, register, registry
from imengine_core.assets.relations import GoalRelation, register_relation, relations
from imengine_core.geometry.se3 import make_T, rot_x, transform_points
from imengine_core.manifest.scene_manifest import Scene
from imengine_core.sim.layout import START_CLEARANCE, _min_distance, resting_pose, scene_layout
from imengine_core.sim.scene import compile_scene
from imengine_core.sim.settle import settle

BOX, LYING = "_test_layout_box", "_test_layout_lying"
REL, REL_WALL = "_test_layout_beside", "_test_layout_on_wall"


class _Size(AssetParams):
    size: float = Field(0.1, ge=0.03, le=0.3)


def _box(p: _Size) -> AssetDesign:
    m = P.box([p.size, 0.8 * p.size, 1.2 * p.size], center=(0, 0, 0.6 * p.size))
    return AssetDesign([VisualPart(m, rgba=(0.3, 0.6, 0.3, 1))], [CollisionPart(m, convex=True)], mass=0.4)


def _lying(p: _Size) -> AssetDesign:
    """A cylinder whose rest rotation lays it on its side."""
    m = P.cylinder(0.02, p.size, center=(0, 0, p.size / 2))
    return AssetDesign([VisualPart(m, rgba=(0.8, 0.5, 0.2, 1))], [CollisionPart(m, convex=True)], mass=0.1,
                       rest_rotation=rot_x(np.pi / 2))


for kind, fn in ((BOX, _box), (LYING, _lying)):
    if kind not in registry():
        register(kind, _Size)(fn)
for name, wall in ((REL, False), (REL_WALL, True)):
    if name not in relations():
        register_relation(GoalRelation(
            name=name, target_kinds=(BOX, LYING), anchor_kinds=(BOX,), needs_wall=wall,
            place_anchor=((lambda a: make_T(t=[-0.3 + 0.05, 0.0, 0.25])) if wall
                          else (lambda a: resting_pose(a, 0.2, np.zeros(2)))),
            sample_goal=lambda target, anchor, T_wa, rng: T_wa,
        ))


def _goal(seed: int, relation: str = REL, target: str = BOX) -> Scene:
    return Scene(id=f"g{seed}", task="goal", target={"asset": target, "params": {"size": 0.06}},
                 anchor={"asset": BOX, "params": {"size": 0.12}}, relation=relation, seed=seed)


def _lowest_z(obj) -> float:
    pts = np.concatenate([obj.asset.mesh.vertices] + [h.vertices for h in obj.asset.collision])
    return float(transform_points(obj.T_wo, pts)[:, 2].min())


def test_goal_layout_is_deterministic_and_seeded():
    a, b, c = scene_layout(_goal(1)), scene_layout(_goal(1)), scene_layout(_goal(2))
    assert [o.name for o in a.objects] == ["anchor", "target"]
    assert a.objects[0].fixed and not a.objects[1].fixed
    assert np.array_equal(a.objects[1].T_wo, b.objects[1].T_wo)
    assert not np.allclose(a.objects[1].T_wo, c.objects[1].T_wo)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("target", [BOX, LYING])
def test_target_rests_on_table_clear_of_anchor_in_front(seed, target):
    layout = scene_layout(_goal(seed, target=target))
    anchor, tgt = layout.objects
    assert _lowest_z(tgt) == pytest.approx(0.0, abs=1e-9)
    R = tgt.T_wo[:3, :3]
    R_rest = tgt.asset.rest_rotation
    # rest rotation then a yaw about world z: the rest frame's z axis is unchanged
    assert np.allclose(R @ R_rest.T @ [0, 0, 1], [0, 0, 1], atol=1e-9)
    sim = compile_scene(layout)
    assert _min_distance(sim, "target", "anchor", 1.0) >= START_CLEARANCE - 1e-9
    # in front of or beside the anchor (the camera is at +x), never behind it
    assert tgt.T_wo[0, 3] > anchor.T_wo[0, 3] - 0.5 * 0.12
    tb = layout.table
    assert abs(tgt.T_wo[0, 3] - tb.x) < tb.size_x / 2 and abs(tgt.T_wo[1, 3] - tb.y) < tb.size_y / 2


def test_start_pose_is_physically_at_rest():
    layout = scene_layout(_goal(4))
    sim = compile_scene(layout)
    res = settle(sim, "target", layout.objects[1].T_wo, seconds=0.5)
    assert res.initial_penetration < 1e-3
    assert res.translation_drift < 5e-3 and res.rotation_drift < 2.0
    assert "anchor" not in res.touching and "table" in res.touching


def test_wall_relation_gets_a_wall_and_the_target_stays_in_front_of_it():
    layout = scene_layout(_goal(0, relation=REL_WALL))
    assert layout.wall is not None
    assert layout.table.x - layout.table.size_x / 2 == pytest.approx(layout.wall.x)
    tgt = layout.objects[1]
    pts = transform_points(tgt.T_wo, tgt.asset.mesh.vertices)
    assert pts[:, 0].min() > layout.wall.x
    sim = compile_scene(layout)
    assert _min_distance(sim, "target", "wall", 1.0) >= START_CLEARANCE - 1e-9


def test_grasp_layout_single_object_near_origin():
    scene = Scene(id="gr", task="grasp", target={"asset": LYING, "params": {"size": 0.1}},
                  grasp_category="paper_cup", seed=5)
    a, b = scene_layout(scene), scene_layout(scene)
    assert [o.name for o in a.objects] == ["object"] and not a.objects[0].fixed
    assert np.array_equal(a.objects[0].T_wo, b.objects[0].T_wo)
    assert _lowest_z(a.objects[0]) == pytest.approx(0.0, abs=1e-9)
    pts = transform_points(a.objects[0].T_wo, a.objects[0].asset.mesh.vertices)
    assert np.linalg.norm(0.5 * (pts[:, :2].min(0) + pts[:, :2].max(0))) < 0.03
