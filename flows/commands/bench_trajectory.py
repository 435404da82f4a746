"""``imengine bench trajectory``: stage (d) on the goal benchmark.

Default (``--goals perceived``): what the build does. The flow runs the pipeline's goal
stages and its trajectory stage (``goal-trajectory``: the build's stages up to the trajectory,
the same settings and re-edits, no acceptance by the evaluator) into ``WORKDIR/<difficulty>``;
a ``bench goal`` workdir is reused from its cache. A scene succeeds when its goal was
validated and the trajectory stage replayed the arm into it; every scene counts. The
evaluation side then checks the relation on the replay's final object pose.

``--goals ground-truth``: the insertion ablation. The relation's ground-truth sampler gives a
goal, ``validate_goal`` refines it, and stage (d) runs on it: the escape path, the forward
insertion MPC with and without the warm start, and the xArm7 replay. Here the evaluator's
relation check accepts the insertion (``accept=``), which the build never has.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from .common import bench_group, check_difficulty, die, select_scenes, user_errors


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
        goals: str = typer.Option("perceived", "--goals",
                                  help="perceived: the build's goals and trajectory stage; ground-truth: the "
                                       "insertion ablation from validated ground-truth goals."),
        difficulty: str = typer.Option("paper", "--difficulty", help="perceived goals: simulated editor's fault "
                                                                       "rates (paper | clean)."),
        max_edits: int = typer.Option(3, "--max-edits", min=1, help="perceived goals: editor calls per scene."),
        workers: int = typer.Option(1, "--workers", min=1, help="perceived goals: scenes the build runs at once."),
        workdir: Path | None = typer.Option(None, "--workdir", help="perceived goals: folder of the build "
                                                                     "(WORKDIR/<difficulty>; a bench goal workdir "
                                                                     "is reused)."),
    ) -> None:
        """Stage (d): the build's trajectories from perceived goals (default), or the insertion ablation."""
        from imengine_core.evaluation.trajectory_benchmark import (
            ARM_PENETRATION_MM,
            evaluate_trajectory_scene,
            summarize_trajectory,
        )

        if goals not in ("perceived", "ground-truth"):
            die(f"--goals: unknown '{goals}'; choose perceived or ground-truth")
        t0 = time.perf_counter()
        rows = []
        with user_errors():
            sel = select_scenes(manifest, "goal", scenes)
            if goals == "perceived":
                _perceived(manifest, sel, check_difficulty(difficulty), max_edits, workers, workdir, as_json, t0)
                return
            for sc in sel:
                r = evaluate_trajectory_scene(sc, warm=not no_warm_start, cold=not no_cold, arm=not no_arm)
                rows.append(r)
                typer.echo(f"{sc.id}: warm={_mark(r, 'insertion_warm_ok')} cold={_mark(r, 'insertion_cold_ok')} "
                           f"arm={_mark(r, 'arm_ok')} {r.get('failed_step', '')} {r.get('reason', '')[:160]} "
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
            table.add_row(task, _cell(cols, "insertion_warm"), _cell(cols, "insertion_cold"), _cell(cols, "arm"),
                          _cell(cols, "arm_clean"), str(cols["seconds"][0]))
        Console(width=120).print(table)
        typer.echo(f"{len(rows)} scenes, wall time {wall:.1f} s")


def _perceived(manifest: Path, sel: list, difficulty: str, max_edits: int, workers: int, workdir: Path | None,
               as_json: bool, t0: float) -> None:
    import tempfile

    from .build import _quiet_console, _with_progress

    _quiet_console()
    from flows.build import run_build
    from imengine_core.dataset.run_manifest import read_run_manifest
    from imengine_core.evaluation.trajectory_benchmark import perceived_row, summarize_perceived

    ids = [s.id for s in sel]
    out = (Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="imengine-bench-trajectory-"))) / difficulty
    build = dict(workers=workers, pipeline="goal-trajectory", ids=ids, difficulty=difficulty, max_edits=max_edits)
    _with_progress(len(ids), list(ids), str(out), lambda: run_build(str(manifest), str(out), **build))
    manifest_rows = {r["id"]: r for r in read_run_manifest(out).to_dict("records")}
    rows = []
    for sc in sel:
        r = perceived_row(sc, out / "scenes" / sc.id, manifest_rows.get(sc.id, {}))
        rows.append(r)
        typer.echo(f"{sc.id}: goal={'ok' if r['goal_ok'] else 'fail'} arm={'ok' if r['arm_ok'] else 'fail'} "
                   f"{r['failed_step']} {r['reason'][:160]}", err=True)
    summary = summarize_perceived(rows)
    wall = time.perf_counter() - t0
    if as_json:
        typer.echo(json.dumps({"summary": summary, "rows": rows, "difficulty": difficulty, "workdir": str(out),
                               "wall_s": round(wall, 2)}, indent=2, default=float))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"Stage (d) from perceived goals, as the build runs it (difficulty '{difficulty}'; "
                        "successes/scenes)")
    for c in ("Task", "Goal validated", "Arm replay", "Relation after replay", "Arm successes with goal roll"):
        table.add_column(c, justify="center")
    for task, cols in summary.items():
        table.add_row(task, *(f"{cols[k][0]}/{cols[k][1]}" for k in ("goal", "arm", "arm_relation", "rolled")))
    Console(width=120).print(table)
    typer.echo(f"{len(rows)} scenes, wall time {wall:.1f} s; build in {out}")


def _mark(row: dict, key: str) -> str:
    """A row's verdict on ``key`` for the progress line: ok, fail, or - where it was not run."""
    return "-" if key not in row else ("ok" if row[key] else "fail")


def _cell(cols: dict, key: str) -> str:
    """A summary column's ``successes/trials``, or - where it was not run."""
    return f"{cols[key][0]}/{cols[key][1]}" if key in cols else "-"
