"""Write stage: the scene's validated goal and episode into ``OUT/dataset.zarr`` (keyed by scene id)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imengine_core.dataset.episodes import Episode, write_episode
from imengine_core.dataset.goals import write_goal
from imengine_core.dataset.lock import dataset_lock

from .common import StageResult, Timer, stage_task
from .scene_state import layout_of
from .trajectory import TRAJECTORY
from .validate import VALIDATION

DATASET = "dataset.zarr"


@stage_task("write")
def write(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    folder = Path(scene_dir)
    root = folder.parent.parent / DATASET
    with Timer() as t:
        val = json.loads((folder / VALIDATION).read_text())
        anchor = next(o for o in layout_of(scene).objects if o.name == "anchor")
        with np.load(folder / TRAJECTORY) as z:
            data = {"timestamp": z["t"], "joint_pos": z["q"], "joint_vel": z["qd"], "action": z["action"],
                    "ee_pose": z["ee_pose"], "object_pose": z["object_pose"], "gripper": z["gripper"]}
        with dataset_lock(folder.parent.parent):
            write_goal(root, scene["id"], scene["relation"], np.asarray(val["T_validated"]), anchor.T_wo,
                       val["translation_drift_m"], val["rotation_drift_deg"])
            write_episode(root, Episode(scene["id"], data))
    return StageResult("write", artifacts={}, metrics={"episode_length": float(len(data["timestamp"]))},
                       seconds=t.seconds)
