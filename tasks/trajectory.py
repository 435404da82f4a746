"""Trajectory stage: an executed xArm7 trajectory that carries the target into the validated goal."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from imengine_core.atomic import atomic_write_bytes, atomic_write_json
from imengine_core.errors import ImEngineError
from imengine_core.trajectory.goal_trajectory import plan_goal_trajectory

from .common import StageResult, Timer, stage_task
from .scene_state import layout_of
from .validate import VALIDATION

TRAJECTORY = "trajectory.npz"
REPLAY_KEYS = ("t", "q", "qd", "action", "ee_pose", "object_pose", "gripper")


class TrajectoryFailed(ImEngineError):
    """Stage (d) found no executable trajectory (escape, grasp, IK or replay failure)."""


@stage_task("trajectory")
def trajectory(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """Plans and replays the arm trajectory; writes ``trajectory.npz`` (the replayed arrays)."""
    folder = Path(scene_dir)
    with Timer() as t:
        val = json.loads((folder / VALIDATION).read_text())
        res = plan_goal_trajectory(layout_of(scene), np.asarray(val["T_validated"], float))
        atomic_write_json(folder / "trajectory.json", {
            "ok": res.ok, "failed_step": res.failed_step, "reason": res.reason,
            "insertion_ok": res.insertion_ok, "insertion_path": res.insertion_path, "seconds": res.seconds,
            "ik_collision_avoidance": res.ik_collision_avoidance, "tries": res.tries,
            "goal_roll_deg": res.goal_roll_deg, "T_goal": res.T_goal,
        })
        if not res.ok:
            raise TrajectoryFailed(f"{res.failed_step}: {res.reason}")
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: getattr(res.replay, k) for k in REPLAY_KEYS})
        atomic_write_bytes(folder / TRAJECTORY, buf.getvalue())
    metrics = {"insertion_ok": float(res.insertion_ok), "final_error_mm": res.replay.final_pos_err * 1000.0,
               "duration_s": float(res.replay.t[-1])}
    return StageResult("trajectory", artifacts={"trajectory": TRAJECTORY, "summary": "trajectory.json"},
                       metrics=metrics, seconds=t.seconds)
