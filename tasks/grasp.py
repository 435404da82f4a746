"""Grasp-scene stages: grasp edit, hand perception, physics validation, functional evaluation, write,
and the xArm7 + ShadowHand rollout of the written grasp.

IO only: each stage reads what earlier stages left in ``OUT/scenes/<id>/`` and calls
one core function (the ``make_grasp_editor`` editor's ``edit``, ``perceive_grasp``,
``validate_grasp``, ``evaluation.functional.functional_check``, ``write_grasp``,
``plan_arm_hand_grasp``). The functional judge runs after the search, on the validated grasp.
The grasp is written before the arm-hand rollout: a grasp the arm cannot execute is
still grasp supervision, and a rerun of the failed scene repeats only the rollout.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imengine_core.atomic import atomic_save_npy, atomic_write_json
from imengine_core.backends import make_depth_estimator, make_grasp_editor, make_hand_estimator
from imengine_core.dataset.grasps import GraspRow, write_grasp
from imengine_core.dataset.lock import dataset_lock
from imengine_core.dataset.scene_files import load_camera, save_image
from imengine_core.edit.config import EditorConfig, parse_editor_config
from imengine_core.edit.prompts import grasp_prompt
from imengine_core.errors import ImEngineError
from imengine_core.evaluation.functional import functional_check
from imengine_core.perception.depth import DepthConfig
from imengine_core.perception.grasp import perceive_grasp
from imengine_core.physics.grasp_pipeline import validate_grasp
from imengine_core.physics.grasp_preview import grasp_views
from imengine_core.physics.grasp_types import GraspSearchConfig
from imengine_core.physics.validated_grasp import rollout_from_record, validated_grasp_record
from imengine_core.robots.shadow_hand import load_shadow_hand

from .common import StageResult, Timer, evaluation_dir, stage_task
from .scene_state import edited_of, layout_of, s0_of, save_edit

HAND_JOINTS = "hand_joints.npy"
GRASP = "grasp.json"
GRASP_IMAGE = "grasp.png"  # the validated robot hand on the object, from the scene's camera
GRASP_CLOSE_IMAGE = "grasp_close.png"  # the same from a close view
GRASP_EVAL = "grasp_evaluation.json"
ARM_HAND = "arm_hand.json"
DATASET = "dataset.zarr"


class GraspRejected(ImEngineError):
    """No candidate passes the hard filters (collision-free, lifted, key fingertips in contact)."""


class ArmHandFailed(ImEngineError):
    """The xArm7 + ShadowHand could not execute the validated grasp (IK, disturbed object or no lift)."""


@stage_task("grasp_edit", remote=True)
def grasp_edit(scene: dict, scene_dir: str, upstream: dict, editor: str | None = None,
               editor_config: dict | None = None) -> StageResult:
    """Draws the category's functional human grasp into ``s0.png``; writes ``edited.png`` and ``edit.json``.

    The hand the editor depicted and its sidecar go to ``OUT/evaluation/<id>/`` only.
    """
    with Timer() as t:
        cfg = parse_editor_config(editor_config)
        # The editor settings choose the backend; the grasp editor draws at the default photometric settings.
        grasp_cfg = EditorConfig().model_copy(update={"backend": editor or cfg.backend})
        ed = make_grasp_editor(grasp_cfg, layout=layout_of(scene), category=scene["grasp_category"],
                               record_dir=evaluation_dir(scene_dir))
        prompt = grasp_prompt(scene["grasp_category"])
        out = ed.edit(s0_of(scene_dir), prompt, np.random.default_rng([int(scene["seed"]), 1]))
        arts = save_edit(scene_dir, out, prompt)
    return StageResult("grasp_edit", artifacts=arts, seconds=t.seconds)


@stage_task("grasp_perceive")
def grasp_perceive(scene: dict, scene_dir: str, upstream: dict, depth_config: dict | None = None) -> StageResult:
    """Hand mask, depth alignment on the visible object, hand grounding; writes ``hand_joints.npy``."""
    folder = Path(scene_dir)
    with Timer() as t:
        obj = layout_of(scene).objects[0]
        image = edited_of(folder)
        # The simulated depth reads the editor's sealed sidecar itself; perception gets none.
        depth = make_depth_estimator(DepthConfig.model_validate(depth_config or {}), record_dir=evaluation_dir(folder))
        gp = perceive_grasp(image, None, s0_of(folder), obj.asset, obj.T_wo,
                            make_hand_estimator(evaluation_dir(folder)), depth,
                            rng=np.random.default_rng([int(scene["seed"]), 2]))
        if gp.hand_mask.sum() == 0:
            raise ImEngineError("perceive: no hand found in the edited image")
        save_image(folder, "hand_mask.png", gp.hand_mask.astype(np.uint8) * 255)
        atomic_save_npy(folder / HAND_JOINTS, gp.joints_w.astype(np.float64))
    return StageResult("grasp_perceive", artifacts={"hand_mask": "hand_mask.png", "joints": HAND_JOINTS},
                       metrics={"hand_mask_px": float(gp.hand_mask.sum())}, seconds=t.seconds)


@stage_task("grasp_validate")
def grasp_validate(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """Retarget + physics grasp search; writes ``grasp.json`` and pictures of the banked grasp
    (``grasp.png``, ``grasp_close.png``); fails the scene when nothing is banked."""
    folder = Path(scene_dir)
    with Timer() as t:
        obj = layout_of(scene).objects[0]
        hand = load_shadow_hand()
        v = validate_grasp(hand, obj.asset, obj.T_wo, np.load(folder / HAND_JOINTS), "ours",
                           GraspSearchConfig(), np.random.default_rng([int(scene["seed"]), 3]),
                           category=scene["grasp_category"])
        s, b = v.search, v.best
        record = validated_grasp_record(v)
        atomic_write_json(folder / GRASP, record)
        if b is None:
            raise GraspRejected(f"no banked grasp among {s.n_candidates} candidates "
                                f"({s.n_collision} collided, {s.n_lift} lifted, "
                                f"{s.n_lift_without_contacts} lifted without thumb/index/middle contact)")
        scene_view, close_view = grasp_views(hand, obj.asset, obj.T_wo, b.T_wr, b.q_post, load_camera(folder))
        save_image(folder, GRASP_IMAGE, scene_view)
        save_image(folder, GRASP_CLOSE_IMAGE, close_view)
    metrics = {"lift_height_m": b.z_lift, "candidates": float(s.n_candidates), "banked": float(len(s.banked)),
               "candidates_per_s": s.candidates_per_s, "reward": b.reward}
    return StageResult("grasp_validate", artifacts={"grasp": GRASP, "validated": GRASP_IMAGE,
                                                    "validated_close": GRASP_CLOSE_IMAGE},
                       metrics=metrics, seconds=t.seconds)


@stage_task("grasp_evaluate")
def grasp_evaluate(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """The category's functional rule on the validated grasp; writes ``grasp_evaluation.json``."""
    folder = Path(scene_dir)
    with Timer() as t:
        record = json.loads((folder / GRASP).read_text())
        obj = layout_of(scene).objects[0]
        fs = functional_check(scene["grasp_category"], obj.asset, rollout_from_record(record))
        atomic_write_json(folder / GRASP_EVAL, {"functional": fs.functional, "reason": fs.reason,
                                                "details": fs.details})
    return StageResult("grasp_evaluate", artifacts={"evaluation": GRASP_EVAL},
                       metrics={"functional": float(fs.functional)}, seconds=t.seconds)


@stage_task("grasp_write")
def grasp_write(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """The validated grasp into ``OUT/dataset.zarr/grasps/`` (keyed by scene id, under the dataset lock)."""
    folder = Path(scene_dir)
    with Timer() as t:
        g = json.loads((folder / GRASP).read_text())
        ev = json.loads((folder / GRASP_EVAL).read_text())
        obj = layout_of(scene).objects[0]
        row = GraspRow(scene_id=scene["id"], category=scene["grasp_category"], object_kind=scene["target"]["asset"],
                       object_params=dict(scene["target"].get("params") or {}), T_wo=obj.T_wo,
                       T_wr=np.asarray(g["T_wr"]), q_pre=np.asarray(g["q_pre"]), q_post=np.asarray(g["q_post"]),
                       lift_height=g["lift_height_m"], tip_contacts=np.asarray(g["tip_contacts"], bool),
                       contact_counts=np.asarray(g["contact_counts"]), functional=bool(ev["functional"]),
                       functional_reason=str(ev["reason"]), reward=g["reward"])
        with dataset_lock(folder.parent.parent):
            write_grasp(folder.parent.parent / DATASET, row)
    return StageResult("grasp_write", artifacts={}, metrics={}, seconds=t.seconds)


@stage_task("grasp_trajectory")
def grasp_trajectory(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """xArm7 + ShadowHand: plan, time and replay the written grasp; the episode into ``dataset.zarr``.

    Writes ``arm_hand.json`` (outcome, base placement, approach, one line per base and approach
    tried) either way;
    the episode goes to ``OUT/dataset.zarr/arm_hand_episodes/`` only when the replay lifted the object.
    """
    from imengine_core.dataset.grasp_episodes import arm_hand_episode, write_arm_hand_episodes
    from imengine_core.trajectory.arm_hand import plan_arm_hand_grasp
    from imengine_core.trajectory.arm_hand_plan import HandGrasp

    folder = Path(scene_dir)
    with Timer() as t:
        g = json.loads((folder / GRASP).read_text())
        obj = layout_of(scene).objects[0]
        grasp = HandGrasp(np.asarray(g["T_wr"], float), np.asarray(g["q_pre"], float), np.asarray(g["q_post"], float))
        res = plan_arm_hand_grasp(obj.asset, obj.T_wo, grasp)
        atomic_write_json(folder / ARM_HAND, {
            "ok": res.ok, "failed_step": res.failed_step, "reason": res.reason, "lift_height_m": res.lift_height,
            "disturbed": res.disturbed, "T_wb": None if res.T_wb is None else res.T_wb.tolist(),
            "bases_tried": res.bases_tried, "attempts": res.attempts, "seconds": res.seconds,
            "approach": None if res.approach is None else {
                "label": res.approach.label, "direction": res.approach.direction.tolist(),
                "standoff_m": res.approach.standoff, "q_approach": res.approach.q_approach.tolist(),
                "clear": res.approach.clear},
        })
        if not res.ok:
            raise ArmHandFailed(f"{res.failed_step}: {res.reason}")
        episode = arm_hand_episode(scene["id"], res.replay)
        with dataset_lock(folder.parent.parent):
            write_arm_hand_episodes(folder.parent.parent / DATASET, [episode])
    return StageResult("grasp_trajectory", artifacts={"arm_hand": ARM_HAND},
                       metrics={"arm_hand_lift_m": res.lift_height, "episode_length": float(episode.length),
                                "bases_tried": float(res.bases_tried)}, seconds=t.seconds)
