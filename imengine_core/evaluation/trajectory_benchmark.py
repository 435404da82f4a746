"""Stage (d) on the goal benchmark (``imengine bench trajectory``): rows and summaries.

``perceived_row`` reads one scene of a ``goal-trajectory`` build (the build's stages up to the
trajectory, no acceptance by the evaluator) and checks the relation on the replay's final object
pose; ``evaluate_trajectory_scene`` is the insertion ablation from ground-truth goals, where the
evaluator's relation check accepts the insertion (``accept=``), which the build never has.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


def evaluate_trajectory_scene(scene, warm: bool = True, cold: bool = True, arm: bool = True) -> dict:
    """Stage (d) on one goal scene of the manifest; a JSON-ready row.

    Args:
        scene: a goal ``Scene`` of the manifest.
        warm: run the insertion MPC warm-started by the reversed escape path.
        cold: run it without the warm start (straight reference from the same free-space start).
        arm: plan and replay the arm trajectory.
    """
    import numpy as np

    from imengine_core.assets.relations import get_relation
    from imengine_core.evaluation.goal_benchmark import task_of
    from imengine_core.evaluation.relations import RelationState, check_relation
    from imengine_core.physics.goal_validation import validate_goal
    from imengine_core.sim.layout import scene_layout
    from imengine_core.sim.scene import compile_scene
    from imengine_core.trajectory.escape import plan_escape
    from imengine_core.trajectory.goal_escape import escape_and_insert
    from imengine_core.trajectory.goal_settings import GoalTrajectorySettings
    from imengine_core.trajectory.goal_trajectory import plan_arm_trajectory
    from imengine_core.trajectory.insertion import insert, straight_reference

    t0 = time.perf_counter()
    sec: dict[str, float] = {}
    row: dict = {"scene": scene.id, "task": task_of(scene.id)}
    layout = scene_layout(scene)
    objs = {o.name: o for o in layout.objects}
    tgt, anc = objs["target"], objs["anchor"]

    def relation(T_wo, touch) -> bool:
        return check_relation(scene.relation, tgt.asset, anc.asset, RelationState(T_wo, anc.T_wo, touch)).ok

    t = time.perf_counter()
    T_gt = get_relation(scene.relation).sample_goal(tgt.asset, anc.asset, anc.T_wo, np.random.default_rng(scene.seed))
    val = validate_goal(compile_scene(layout), "target", [T_gt])
    sec["validation"] = time.perf_counter() - t
    row["goal_valid"] = bool(val.ok)
    if not val.ok:
        row.update(arm_ok=False, failed_step="physics", reason=val.reason, seconds=time.perf_counter() - t0,
                   stage_seconds=sec)
        return row
    T_goal = val.T_validated
    row["goal_relation_ok"] = relation(T_goal, val.touching)
    st = GoalTrajectorySettings()

    t = time.perf_counter()
    if warm:
        # Escape paths at the clearances of the settings, each checked by the warm-started MPC (the first
        # that goes in is kept), as in ``plan_goal_trajectory``.
        esc, ins, esc_tries = escape_and_insert(layout, T_goal, st, accept=relation)
        row["insertion_warm_ok"] = bool(ins is not None and ins.ok)
        row["insertion_warm_reason"] = ins.reason if ins is not None else "no escape path"
        row["escape_tries"] = esc_tries
    else:
        esc = plan_escape(compile_scene(layout), "target", T_goal, "anchor", st.escape)
    sec["escape_insertion_warm"] = time.perf_counter() - t
    row["escape_ok"], row["escape_steps"] = bool(esc.ok), int(esc.steps)
    path = esc.insertion()
    if cold:
        t = time.perf_counter()
        ins = insert(layout, T_goal, straight_reference(path[0], T_goal), settings=st.insertion, accept=relation,
                     warm_start=False)
        sec["insertion_cold"] = time.perf_counter() - t
        row["insertion_cold_ok"] = bool(ins.ok)
        row["insertion_cold_reason"] = ins.reason
    if not esc.ok:
        row.update(arm_ok=False, failed_step="escape", reason=f"escape path did not clear the anchor "
                   f"(clearance {esc.clearance * 1000:.1f} mm)")
    elif arm:
        res = plan_arm_trajectory(layout, T_goal, path, st)
        sec.update({f"arm_{k}": v for k, v in res.seconds.items()})
        rep = res.replay
        rel_ok = bool(rep is not None and rep.T_final is not None and relation(rep.T_final, rep.touching))
        ok = bool(res.ok and rel_ok)
        row.update(arm_ok=ok, arm_at_goal=bool(res.ok), arm_relation_ok=rel_ok,
                   failed_step="" if ok else (res.failed_step or "relation"),
                   reason=res.reason if not res.ok else ("" if rel_ok else "relation does not hold after the replay"),
                   ik_collision_avoidance=res.ik_collision_avoidance, tries=res.tries,
                   goal_roll_deg=round(res.goal_roll_deg, 1))
        if rep is not None:
            row.update(final_error_mm=rep.final_pos_err * 1000.0, final_error_deg=rep.final_rot_err_deg,
                       arm_penetration_mm=rep.arm_penetration * 1000.0, duration_s=float(rep.t[-1]))
    row["seconds"] = time.perf_counter() - t0
    row["stage_seconds"] = sec
    return row


ARM_PENETRATION_MM = 5.0  # deepest robot contact with table, wall or anchor of a clean arm replay [mm]


def clean_arm_success(row: dict, max_penetration_mm: float = ARM_PENETRATION_MM) -> bool:
    """An arm success whose replay never pushed the robot deeper than ``max_penetration_mm`` into the table,
    wall or anchor. The replay's position servos can force a link through a thin fixed part (a few centimetres
    into a bar holder) and still leave the object at the goal, which no real arm could."""
    return bool(row.get("arm_ok")) and float(row.get("arm_penetration_mm", 0.0)) <= max_penetration_mm


def summarize_trajectory(rows: list[dict]) -> dict[str, dict[str, list[float]]]:
    """``{task or 'overall': {column: [successes, trials]}}`` for the insertion (warm, cold) and arm columns
    (``arm_clean``: arm successes with the robot at most ``ARM_PENETRATION_MM`` inside anything)."""
    out: dict[str, dict[str, list[float]]] = {}  # [successes, trials]; "seconds": [mean s, trials]
    tasks = list(dict.fromkeys(r["task"] for r in rows)) + ["overall"]
    for task in tasks:
        sel = [r for r in rows if task in ("overall", r["task"])]
        cols: dict[str, list[float]] = {}
        for key, col in (("insertion_warm_ok", "insertion_warm"), ("insertion_cold_ok", "insertion_cold"),
                         ("arm_ok", "arm")):
            have = [r for r in sel if key in r]
            if have:
                cols[col] = [sum(bool(r[key]) for r in have), len(have)]
        have = [r for r in sel if "arm_ok" in r]
        if have:
            cols["arm_clean"] = [sum(clean_arm_success(r) for r in have), len(have)]
        cols["seconds"] = [round(sum(r["seconds"] for r in sel) / max(len(sel), 1), 1), len(sel)]
        out[task] = cols
    return out


def perceived_row(scene, folder: Path, row: dict) -> dict:
    """The trajectory figures of one scene of a ``goal-trajectory`` build (evaluation side)."""
    import numpy as np

    from imengine_core.dataset.run_manifest import cell_number
    from imengine_core.evaluation.goal_benchmark import task_of
    from imengine_core.evaluation.relations import RelationState, check_relation
    from imengine_core.geometry.se3 import T_from_pos_quat
    from imengine_core.sim.contacts import touching
    from imengine_core.sim.layout import scene_layout
    from imengine_core.sim.scene import compile_scene

    stage = row.get("failed_stage") or ""
    goal_ok = row.get("status") == "succeeded" or stage == "trajectory"
    out = {"scene": scene.id, "task": task_of(scene.id), "goal_ok": bool(goal_ok),
           "arm_ok": row.get("status") == "succeeded", "failed_step": stage, "reason": row.get("reason") or "",
           "edit_calls": int(cell_number(row.get("edit_calls"))), "seconds": cell_number(row.get("trajectory_seconds"))}
    tj = folder / "trajectory.json"
    if goal_ok and tj.exists():
        t = json.loads(tj.read_text())
        out.update(goal_roll_deg=float(t.get("goal_roll_deg") or 0.0), failed_step=t.get("failed_step") or stage,
                   insertion_ok=bool(t.get("insertion_ok")))
    npz = folder / "trajectory.npz"
    if out["arm_ok"] and npz.exists():
        pose = np.load(npz)["object_pose"][-1]  # (7,): position [m] + quaternion (w, x, y, z)
        T_final = T_from_pos_quat(pose[:3], pose[3:])
        layout = scene_layout(scene)
        objs = {o.name: o for o in layout.objects}
        sim = compile_scene(layout)
        sim.set_object_pose("target", T_final)
        rel = check_relation(scene.relation, objs["target"].asset, objs["anchor"].asset,
                             RelationState(T_final, objs["anchor"].T_wo, touching(sim, "target")))
        out.update(arm_relation_ok=bool(rel.ok), relation_reason=rel.reason,
                   final_error_mm=cell_number(row.get("trajectory_final_error_mm")))
    return out


def summarize_perceived(rows: list[dict]) -> dict[str, dict[str, list[int]]]:
    """``{task or 'overall': {column: [successes, scenes]}}``: goals, arm replays, replays whose final pose
    holds the relation, and how many arm successes needed the symmetric goal roll (every scene counts)."""
    out: dict[str, dict[str, list[int]]] = {}
    for task in list(dict.fromkeys(r["task"] for r in rows)) + ["overall"]:
        sel = [r for r in rows if task in ("overall", r["task"])]
        n = len(sel)
        out[task] = {
            "goal": [sum(r["goal_ok"] for r in sel), n],
            "arm": [sum(r["arm_ok"] for r in sel), n],
            "arm_relation": [sum(bool(r.get("arm_relation_ok")) for r in sel), n],
            "rolled": [sum(r["arm_ok"] and abs(r.get("goal_roll_deg", 0.0)) > 0 for r in sel),
                       sum(r["arm_ok"] for r in sel)],
        }
    return out
