"""``imengine bench trajectory``: stage (d) on the goal benchmark, from physics-validated ground-truth goals.

For each scene the relation's ground-truth sampler gives a goal, ``validate_goal``
refines it, and stage (d) runs on it: the escape path, the forward insertion MPC
with and without the warm start, and the xArm7 pick-and-carry replay. A replay
succeeds when the object ends within 1 cm / 5 deg of the validated goal and the
relation predicate holds on its final pose (evaluation side, like ``bench goal``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from .common import bench_group, user_errors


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
    from imengine_core.trajectory.goal_trajectory import (
        GoalTrajectorySettings,
        escape_and_insert,
        plan_arm_trajectory,
    )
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
    wall or anchor. The replay's position servos can force a link through a thin fixed part (scissor-3 at
    23eccfc: 31 mm into the bar holder) and still leave the object at the goal, which no real arm could."""
    return bool(row.get("arm_ok")) and float(row.get("arm_penetration_mm", 0.0)) <= max_penetration_mm


def summarize_trajectory(rows: list[dict]) -> dict[str, dict[str, list[int]]]:
    """``{task or 'overall': {column: [successes, trials]}}`` for the insertion (warm, cold) and arm columns
    (``arm_clean``: arm successes with the robot at most ``ARM_PENETRATION_MM`` inside anything)."""
    out: dict[str, dict[str, list[int]]] = {}
    tasks = list(dict.fromkeys(r["task"] for r in rows)) + ["overall"]
    for task in tasks:
        sel = [r for r in rows if task in ("overall", r["task"])]
        cols = {}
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


def register(app: typer.Typer) -> None:
    bench = bench_group(app)

    @bench.command("trajectory")
    def trajectory(
        manifest: Path = typer.Option(Path("assets/manifests/goal_benchmark.yaml"), "--manifest",
                                      help="Goal benchmark manifest (YAML)."),
        scenes: str = typer.Option("", "--scenes", help="Comma-separated scene ids (default: all goal scenes)."),
        no_warm_start: bool = typer.Option(False, "--no-warm-start",
                                           help="Run the insertion MPC only without the warm start."),
        no_cold: bool = typer.Option(False, "--no-cold", help="Skip the insertion MPC without the warm start."),
        no_arm: bool = typer.Option(False, "--no-arm", help="Skip the arm plan and replay."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON with per-scene rows instead of the table."),
    ) -> None:
        """Stage (d) on physics-validated ground-truth goals: insertion MPC warm vs cold, arm replay, reasons."""
        from imengine_core.dataset.scene_manifest import load_manifest

        t0 = time.perf_counter()
        rows = []
        with user_errors():
            man = load_manifest(manifest)
            ids = [s.strip() for s in scenes.split(",") if s.strip()]
            sel = [man.scene(i) for i in ids] if ids else [s for s in man.scenes if s.task == "goal"]
            for sc in sel:
                r = evaluate_trajectory_scene(sc, warm=not no_warm_start, cold=not no_cold, arm=not no_arm)
                rows.append(r)
                mark = lambda k: "-" if k not in r else ("ok" if r[k] else "fail")  # noqa: E731
                typer.echo(f"{sc.id}: warm={mark('insertion_warm_ok')} cold={mark('insertion_cold_ok')} "
                           f"arm={mark('arm_ok')} {r.get('failed_step', '')} {r.get('reason', '')[:160]} "
                           f"({r['seconds']:.0f} s)", err=True)
        summary = summarize_trajectory(rows)
        wall = time.perf_counter() - t0
        if as_json:
            typer.echo(json.dumps({"summary": summary, "rows": rows, "wall_s": round(wall, 2)}, indent=2,
                                  default=float))
            return
        from rich.console import Console
        from rich.table import Table

        table = Table(title="Stage (d) from validated ground-truth goals (successes/trials)")
        for c in ("Task", "Insertion warm", "Insertion cold", "Arm replay", f"Arm, <= {ARM_PENETRATION_MM:g} mm in",
                  "s/scene"):
            table.add_column(c, justify="center")
        for task, cols in summary.items():
            cell = lambda k: f"{cols[k][0]}/{cols[k][1]}" if k in cols else "-"  # noqa: E731
            table.add_row(task, cell("insertion_warm"), cell("insertion_cold"), cell("arm"), cell("arm_clean"),
                          str(cols["seconds"][0]))
        Console(width=120).print(table)
        typer.echo(f"{len(rows)} scenes, wall time {wall:.1f} s")
