"""Validate stage: physics refinement of the perceived goal pose (MuJoCo)."""

from __future__ import annotations

from pathlib import Path

from imengine_core.dataset.atomic import atomic_write_json
from imengine_core.dataset.scene_files import save_image
from imengine_core.errors import ImEngineError
from imengine_core.physics.goal_validation import validate_goal
from imengine_core.sim.preview import pose_overlay, render_layout, with_pose
from imengine_core.sim.scene import compile_scene

from .common import StageResult, Timer, stage_task
from .scene_state import layout_of, pose_hypotheses_of, s0_of

VALIDATION = "validation.json"


class PhysicsRejected(ImEngineError):
    """No candidate around the perceived pose survives physics."""


@stage_task("validate")
def validate(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """Simulates perturbations of the pose hypotheses; writes ``validation.json`` and ``validated.png``."""
    folder = Path(scene_dir)
    with Timer() as t:
        layout = layout_of(scene)
        res = validate_goal(compile_scene(layout), "target", pose_hypotheses_of(folder))
        atomic_write_json(folder / VALIDATION, {
            "ok": res.ok, "T_validated": res.T_validated, "T_start": res.T_start,
            "translation_drift_m": res.translation_drift, "rotation_drift_deg": res.rotation_drift,
            "rejections": res.rejections, "accepted": res.accepted, "candidates": res.n_candidates,
            "rounds": res.rounds, "touching": sorted(res.touching), "candidates_per_s": res.candidates_per_s,
        })
        if not res.ok:
            raise PhysicsRejected(res.reason)
        s0 = s0_of(folder)
        img = render_layout(with_pose(layout, "target", res.T_validated), s0.camera)
        save_image(folder, "validated.png", pose_overlay(img, layout, "target", res.T_validated, s0.camera,
                                                         colour=(40, 120, 255), alpha=0.25))
    metrics = {"translation_drift_mm": res.translation_drift * 1000.0, "rotation_drift_deg": res.rotation_drift,
               "accepted": float(res.accepted), "candidates": float(res.n_candidates),
               "rounds": float(res.rounds), "candidates_per_s": res.candidates_per_s}
    return StageResult("validate", artifacts={"validation": VALIDATION, "validated": "validated.png"},
                       metrics=metrics, seconds=t.seconds)
