"""Evaluate stage (ground-truth side): perception errors against the sealed record, relation check.

The only stage that reads ``OUT/evaluation/<id>``. It never fails a scene for a
bad score: scores are data (``evaluate_*`` columns of the run manifest).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imengine_core.atomic import atomic_write_json
from imengine_core.dataset.scene_files import load_image
from imengine_core.evaluation.goal_metrics import goal_perception_metrics
from imengine_core.evaluation.relations import RelationState, check_relation
from imengine_core.sealed.record import RECORD_FILE, read_record
from imengine_core.sealed.sidecar import SIDECAR_DEPTH_KEY, SIDECAR_FILE, read_sidecar

from .common import StageResult, Timer, evaluation_dir, stage_task
from .scene_state import layout_of
from .validate import VALIDATION


@stage_task("evaluate")
def evaluate(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    folder = Path(scene_dir)
    with Timer() as t:
        objs = {o.name: o for o in layout_of(scene).objects}
        metrics: dict[str, float] = {}
        sealed = evaluation_dir(folder)
        if (sealed / RECORD_FILE).exists():  # real editors leave no ground truth
            record = read_record(sealed)
            pose = json.loads((folder / "pose.json").read_text())
            sidecar = read_sidecar(sealed) if (sealed / SIDECAR_FILE).exists() else {}
            mask = load_image(folder / "mask_target.png") > 0
            metrics = goal_perception_metrics(record, np.asarray(pose["T_wo"]), mask,
                                              np.load(folder / "depth_aligned.npy"), sidecar.get(SIDECAR_DEPTH_KEY),
                                              objs["target"].asset.annotations)
        reason = ""
        if (folder / VALIDATION).exists():  # absent in perception-only runs (``imengine bench perception``)
            val = json.loads((folder / VALIDATION).read_text())
            rel = check_relation(scene["relation"], objs["target"].asset, objs["anchor"].asset,
                                 RelationState(np.asarray(val["T_validated"]), objs["anchor"].T_wo,
                                               frozenset(val["touching"])))
            metrics["relation_ok"] = float(rel.ok)
            reason = rel.reason
        atomic_write_json(folder / "evaluation.json", {**metrics, "relation_reason": reason})
    return StageResult("evaluate", artifacts={"evaluation": "evaluation.json"}, metrics=metrics, seconds=t.seconds)
