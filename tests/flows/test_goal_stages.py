"""The goal stages on a real benchmark scene, called as plain functions (``.fn``).

Perception never reads the sealed record: deleting it from ``OUT/evaluation/<id>``
before perception gives the same answer (the simulated depth reads only the sealed
sidecar beside it). A changed anchor is rejected with ``anchor_changed`` instead of
yielding a pose.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from imengine_core.manifest.scene_manifest import load_manifest
from tasks.common import evaluation_dir, scene_dir
from tasks.edit import edit
from tasks.perceive import perceive
from tasks.render import render

MANIFEST = Path(__file__).resolve().parents[2] / "assets" / "manifests" / "goal_benchmark.yaml"


def _scene(sid: str) -> dict:
    return load_manifest(MANIFEST).scene(sid).model_dump(mode="json")


def _run_to_edit(out: Path, sid: str, editor_config=None) -> tuple[dict, Path]:
    scene = _scene(sid)
    folder = scene_dir(out, sid)
    folder.mkdir(parents=True)
    render.fn(scene=scene, scene_dir=str(folder), upstream={})
    edit.fn(scene=scene, scene_dir=str(folder), upstream={}, editor="simulated", editor_config=editor_config)
    return scene, folder


@pytest.mark.slow
def test_perception_gives_the_same_answer_without_the_sealed_record(tmp_path):
    scene, folder = _run_to_edit(tmp_path / "a", "wine2-0")
    assert (evaluation_dir(folder) / "evaluation_record.json").exists()
    perceive.fn(scene=scene, scene_dir=str(folder), upstream={})
    with_record = json.loads((folder / "pose.json").read_text())
    (evaluation_dir(folder) / "evaluation_record.json").unlink()
    perceive.fn(scene=scene, scene_dir=str(folder), upstream={})
    without = json.loads((folder / "pose.json").read_text())
    np.testing.assert_array_equal(np.asarray(with_record["T_wo"]), np.asarray(without["T_wo"]))
    assert with_record["hypotheses"] == without["hypotheses"]


@pytest.mark.slow
def test_altered_anchor_is_rejected_as_anchor_changed(tmp_path):
    scene, folder = _run_to_edit(tmp_path, "mug-0", editor_config={"faults": {"anchor_altered": True}})
    with pytest.raises(Exception, match="anchor_changed"):
        perceive.fn(scene=scene, scene_dir=str(folder), upstream={})
    assert not (folder / "pose.json").exists()
