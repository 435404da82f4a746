"""The grasp stages on a benchmark scene, called as plain functions (``.fn``): edit, perception,
physics validation, functional evaluation, the ``dataset.zarr/grasps`` row and the arm-hand episode."""

import json
from pathlib import Path

import numpy as np
import pytest

from imengine_core.dataset.grasp_episodes import read_arm_hand_episodes
from imengine_core.dataset.grasps import read_grasps
from imengine_core.manifest.scene_manifest import load_manifest
from tasks.common import evaluation_dir, scene_dir
from tasks.grasp import (
    ARM_HAND,
    GRASP,
    GraspRejected,
    grasp_edit,
    grasp_evaluate,
    grasp_perceive,
    grasp_trajectory,
    grasp_validate,
    grasp_write,
)
from tasks.pipeline import GRASP_STAGES
from tasks.render import render

MANIFEST = Path(__file__).resolve().parents[2] / "assets" / "manifests" / "grasp_benchmark.yaml"


def test_grasp_stages_in_the_default_pipeline():
    names = [s.name for s in GRASP_STAGES]
    assert names[0] == "render"
    assert names == ["render", "grasp_edit", "grasp_perceive", "grasp_validate", "grasp_evaluate", "grasp_write",
                     "grasp_trajectory"]


@pytest.fixture(scope="module")
def sprayer_written(tmp_path_factory):
    """trigger_sprayer-0 through render, edit, perception, validation, evaluation and the grasp row."""
    root = tmp_path_factory.mktemp("grasp_stages")
    sid = "trigger_sprayer-0"
    scene = load_manifest(MANIFEST).scene(sid).model_dump(mode="json")
    folder = scene_dir(root, sid)
    folder.mkdir(parents=True)
    kw = dict(scene=scene, scene_dir=str(folder), upstream={})
    render.fn(**kw)
    grasp_edit.fn(**kw, editor="simulated")
    grasp_perceive.fn(**kw)
    try:
        res = grasp_validate.fn(**kw)
    except GraspRejected as e:  # the rejection is data, with the counts
        res = e
    if not isinstance(res, GraspRejected):
        grasp_evaluate.fn(**kw)
        grasp_write.fn(**kw)
    return root, sid, folder, kw, res


@pytest.mark.slow
def test_trigger_sprayer_grasp_into_the_dataset(sprayer_written):
    root, sid, folder, kw, res = sprayer_written
    assert (evaluation_dir(folder) / "grasp_record.json").exists()
    if isinstance(res, GraspRejected):
        pytest.fail(f"no banked grasp: {res}; {json.loads((folder / GRASP).read_text())}")
    assert res.metrics["lift_height_m"] >= 0.15
    g = json.loads((folder / GRASP).read_text())
    assert all(g["tip_contacts"][:3])
    rows = read_grasps(root / "dataset.zarr")
    assert rows["scene_id"].tolist() == [sid]
    assert rows["lift_height"][0] >= 0.15 and rows["tip_contacts"][0][:3].all()
    assert np.allclose(rows["T_wr"][0], g["T_wr"]) and rows["q_post"].shape == (1, 22)


# The validated hand sits round the sprayer within millimetres (physics/pregrasp_ik.py): the
# arm reaches it only along an approach chosen by trajectory/hand_approach.py.
@pytest.mark.slow
def test_trigger_sprayer_arm_hand_rollout_into_the_dataset(sprayer_written):
    root, sid, folder, kw, res = sprayer_written
    if isinstance(res, GraspRejected):
        pytest.fail(f"no banked grasp: {res}")
    traj = grasp_trajectory.fn(**kw)
    assert traj.metrics["arm_hand_lift_m"] >= 0.15
    store = read_arm_hand_episodes(root / "dataset.zarr")
    assert store.scene_ids == [sid] and store.episode_ends[-1] == traj.metrics["episode_length"]
    ep = store.episode(sid)
    assert ep.data["object_pose"][-1, 2] - ep.data["object_pose"][0, 2] >= 0.15  # lifted in the recorded episode
    assert json.loads((folder / ARM_HAND).read_text())["ok"]
