"""The relation gate of the validate stage: a validated goal that fails its relation is rejected
(``RelationRejected``, an ``EditRejected``, so the scene asks the editor again)."""

from __future__ import annotations

import numpy as np
import pytest

from imengine_core.assets.registry import build_asset
from imengine_core.errors import EditRejected
from imengine_core.geometry.se3 import make_T
from imengine_core.sim.scene import SceneLayout, SceneObject
from tasks.validate import RelationRejected, relation_gate
from tests.evaluation.test_goal_benchmark import REL  # registers the shelf predicate and the block asset


@pytest.fixture(scope="module")
def layout(cache_dir):
    shelf = build_asset("_bench_test_block", {"size": 0.2, "height": 0.1}, cache_dir)
    block = build_asset("_bench_test_block", {"size": 0.05, "height": 0.04}, cache_dir)
    return SceneLayout([SceneObject("anchor", shelf, make_T(), fixed=True),
                        SceneObject("target", block, make_T(t=[0.3, 0.2, 0.0]))])


def test_the_gate_passes_a_goal_in_the_relation_and_names_why_one_is_not(layout):
    scene = {"id": "blk-0", "relation": REL}
    ok = relation_gate(scene, layout, make_T(t=[0.0, 0.0, 0.10]), {"anchor"})
    assert ok is not None and ok.ok
    beside = relation_gate(scene, layout, make_T(t=[0.3, 0.0, 0.0]), {"table"})
    assert beside is not None and not beside.ok and "not on the shelf" in beside.reason
    assert issubclass(RelationRejected, EditRejected)


def test_a_relation_without_predicate_is_not_gated(layout):
    assert relation_gate({"id": "x", "relation": "_no_such_predicate"}, layout, np.eye(4), set()) is None
