"""Manifest validation: every error names the scene id and the field."""

import numpy as np
import pytest
import yaml
from pydantic import Field

from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, register, registry
from imengine_core.assets.relations import GoalRelation, register_relation, relations
from imengine_core.errors import ManifestError
from imengine_core.geometry.se3 import make_T
from imengine_core.manifest.scene_manifest import load_manifest, parse_manifest


class _BoxParams(AssetParams):
    size: float = Field(0.05, ge=0.02, le=0.2)


if "_manifest_box" not in registry():
    @register("_manifest_box", _BoxParams)
    def _box(p: _BoxParams) -> AssetDesign:
        m = P.box([p.size] * 3, center=(0, 0, p.size / 2))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=0.1)

if "_manifest_on" not in relations():
    register_relation(GoalRelation(
        name="_manifest_on", target_kinds=("_manifest_box",), anchor_kinds=("_manifest_box",), needs_wall=False,
        place_anchor=lambda a: np.eye(4), sample_goal=lambda t, a, T_wa, rng: make_T(t=[0, 0, 0.1]),
    ))


def _goal(**over):
    s = {"id": "box-0", "task": "goal", "description": "put the box on the box",
         "target": {"asset": "_manifest_box", "params": {"size": 0.05}},
         "anchor": {"asset": "_manifest_box", "params": {}}, "relation": "_manifest_on", "seed": 0}
    s.update(over)
    return s


def _err(scenes) -> ManifestError:
    with pytest.raises(ManifestError) as e:
        parse_manifest({"scenes": scenes})
    return e.value


def test_valid_manifest_loads(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump({"name": "t", "scenes": [_goal(), _goal(id="box-1", seed=1)]}))
    m = load_manifest(p)
    assert [s.id for s in m.scenes] == ["box-0", "box-1"]
    assert m.scene("box-1").seed == 1


def test_plain_list_is_accepted():
    assert len(parse_manifest([_goal()]).scenes) == 1


def test_unknown_key_names_scene_and_field():
    e = _err([_goal(colour="red")])
    assert e.scene == "box-0" and e.field == "colour"
    assert "box-0" in str(e) and "colour" in str(e)


def test_unknown_asset_lists_known_ones():
    e = _err([_goal(target={"asset": "teapot", "params": {}})])
    assert e.scene == "box-0" and e.field == "target.asset"
    assert "teapot" in str(e) and "_manifest_box" in str(e)


def test_out_of_range_param_names_the_param():
    e = _err([_goal(target={"asset": "_manifest_box", "params": {"size": 3.0}})])
    assert e.field == "target.params.size"
    assert "box-0" in str(e)


def test_unknown_param_names_the_param():
    e = _err([_goal(anchor={"asset": "_manifest_box", "params": {"height": 1}})])
    assert e.field == "anchor.params.height"


def test_duplicate_ids_rejected():
    e = _err([_goal(), _goal()])
    assert e.scene == "box-0" and e.field == "id" and "duplicate" in str(e)


def test_goal_scene_needs_anchor_and_relation():
    s = _goal()
    del s["anchor"]
    assert _err([s]).field == "anchor"
    e = _err([_goal(relation="levitate")])
    assert e.field == "relation" and "_manifest_on" in str(e)


def test_grasp_scene_fields():
    g = {"id": "g-0", "task": "grasp", "target": {"asset": "_manifest_box"}, "grasp_category": "teacup"}
    e = _err([g])
    assert e.scene == "g-0" and e.field == "grasp_category" and "power_drill" in str(e)
    g2 = dict(g, grasp_category="power_drill", relation="_manifest_on")
    assert _err([g2]).field == "anchor"


def test_bad_task_and_missing_file(tmp_path):
    assert _err([_goal(task="dance")]).field == "task"
    with pytest.raises(ManifestError, match="not found"):
        load_manifest(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenes: [unclosed")
    with pytest.raises(ManifestError, match="not valid YAML"):
        load_manifest(bad)


def test_unknown_scene_lookup_lists_scenes():
    m = parse_manifest([_goal()])
    with pytest.raises(ManifestError, match="box-0"):
        m.scene("box-9")
