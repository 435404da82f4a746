"""Validate stage: physics refinement of the perceived goal pose (MuJoCo), then the relation gate."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imengine_core.atomic import atomic_write_json
from imengine_core.dataset.scene_files import save_image
from imengine_core.errors import EditRejected, ImEngineError
from imengine_core.evaluation.relations import RelationResult, RelationState, check_relation, get_predicate
from imengine_core.physics.goal_validation import validate_goal
from imengine_core.sim.preview import pose_overlay, render_layout, with_pose
from imengine_core.sim.scene import compile_scene

from .common import StageResult, Timer, stage_task
from .scene_state import layout_of, pose_hypotheses_of, s0_of

VALIDATION = "validation.json"


class PhysicsRejected(EditRejected):
    """No candidate around the perceived pose survives physics."""


class RelationRejected(EditRejected):
    """The validated goal does not satisfy the scene's relation."""


def relation_gate(scene: dict, layout, T_validated, touching) -> RelationResult | None:
    """The scene's relation predicate on the validated goal (``None``: the relation has none).

    Uses the assets' annotations and the simulated state only, never the sealed record.
    """
    try:
        get_predicate(scene["relation"])
    except ImEngineError:
        return None
    objs = {o.name: o for o in layout.objects}
    return check_relation(scene["relation"], objs["target"].asset, objs["anchor"].asset,
                          RelationState(np.asarray(T_validated), objs["anchor"].T_wo, frozenset(touching)))


@stage_task("validate")
def validate(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """Simulates perturbations of the pose hypotheses, then checks the relation on the validated goal
    (the relation gate); writes ``validation.json`` and ``validated.png``.

    Raises:
        PhysicsRejected: no candidate survives physics.
        RelationRejected: the validated goal fails the scene's relation predicate, so that no
            written goal fails its own task.
    """
    folder = Path(scene_dir)
    with Timer() as t:
        layout = layout_of(scene)
        res = validate_goal(compile_scene(layout), "target", pose_hypotheses_of(folder))
        gate = relation_gate(scene, layout, res.T_validated, res.touching) if res.ok else None
        atomic_write_json(folder / VALIDATION, {
            "ok": res.ok and (gate is None or gate.ok), "T_validated": res.T_validated, "T_start": res.T_start,
            "translation_drift_m": res.translation_drift, "rotation_drift_deg": res.rotation_drift,
            "rejections": res.rejections, "accepted": res.accepted, "candidates": res.n_candidates,
            "rounds": res.rounds, "touching": sorted(res.touching), "candidates_per_s": res.candidates_per_s,
            "relation_checked": gate is not None, "relation_ok": None if gate is None else gate.ok,
            "relation_reason": "" if gate is None else gate.reason,
        })
        if not res.ok:
            raise PhysicsRejected(res.reason)
        if gate is not None and not gate.ok:
            raise RelationRejected(f"the validated goal fails relation '{scene['relation']}': {gate.reason}")
        s0 = s0_of(folder)
        img = render_layout(with_pose(layout, "target", res.T_validated), s0.camera)
        save_image(folder, "validated.png", pose_overlay(img, layout, "target", res.T_validated, s0.camera,
                                                         colour=(40, 120, 255), alpha=0.25))
    metrics = {"translation_drift_mm": res.translation_drift * 1000.0, "rotation_drift_deg": res.rotation_drift,
               "accepted": float(res.accepted), "candidates": float(res.n_candidates),
               "rounds": float(res.rounds), "candidates_per_s": res.candidates_per_s}
    return StageResult("validate", artifacts={"validation": VALIDATION, "validated": "validated.png"},
                       metrics=metrics, seconds=t.seconds)
