"""The anchor verdict on goal-benchmark scenes that it once judged wrongly.

``dish2-0`` (plate pixels in front of the rack that the target mask misses) and
``wine1-3`` (thin bars blurred by the depth model) are unchanged anchors; with the
editor's ``anchor_altered`` fault, ``dish2-4`` and ``hanger-4`` are altered ones
(a rack and a wall plate slid mostly within their own plane). Perception runs up
to the verdict exactly as ``perceive_goal`` does (pose estimation is not needed).
"""

import tempfile
from pathlib import Path

import numpy as np
import pytest

from imengine_core.backends import make_depth_estimator, make_editor
from imengine_core.edit.config import EditorConfig, FaultConfig
from imengine_core.edit.prompts import goal_prompt
from imengine_core.manifest.scene_manifest import load_manifest
from imengine_core.perception import goal as goal_perception
from imengine_core.sim.layout import scene_layout
from imengine_core.sim.render import SceneRenderer
from imengine_core.sim.scene import compile_scene
from imengine_core.sim.view import objects_aabb, select_view

MANIFEST = Path(__file__).resolve().parents[2] / "assets" / "manifests" / "goal_benchmark.yaml"


class _Verdict(Exception):
    """Raised in place of pose estimation: perception got past the anchor verdict."""


def _perceive_to_verdict(scene_id: str, fault: bool, cache_dir: str, monkeypatch) -> tuple[bool, str]:
    scene = load_manifest(MANIFEST).scene(scene_id)
    layout = scene_layout(scene, cache_dir=cache_dir)
    with SceneRenderer(compile_scene(layout)) as r:
        s0 = r.render(select_view(objects_aabb(layout)))
    cfg = EditorConfig(faults=FaultConfig(anchor_altered=True)) if fault else None
    editor = make_editor(cfg, layout=layout, relation=scene.relation, record_dir=tempfile.mkdtemp())
    edited = editor.edit(s0, goal_prompt(scene.description), np.random.default_rng(scene.seed))
    target = next(o.asset for o in layout.objects if o.name == "target")

    def stop(*args, **kwargs):
        raise _Verdict

    monkeypatch.setattr(goal_perception, "estimate_pose", stop)
    try:
        goal_perception.perceive_goal(edited.image, edited.sidecar, s0, target, make_depth_estimator(),
                                      seed=scene.seed)
    except _Verdict:
        return True, ""
    except goal_perception.PerceptionRejected as e:
        return False, e.reason
    raise AssertionError("perception returned without estimating a pose")


@pytest.mark.slow
@pytest.mark.parametrize("scene_id, fault", [("dish2-0", False), ("wine1-3", False),
                                             ("dish2-4", True), ("hanger-4", True)])
def test_anchor_verdict_on_benchmark_scene(scene_id, fault, cache_dir, monkeypatch):
    accepted, reason = _perceive_to_verdict(scene_id, fault, cache_dir, monkeypatch)
    if fault:
        assert not accepted and reason == "anchor_changed"
    else:
        assert accepted, reason
