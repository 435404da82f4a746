"""``imengine bench goal``: the goal benchmark (paper: Table 2), ours against the baselines.

``ours`` is the build: the flow runs the pipeline's goal stages (``goal-generation``: render,
edit, perceive, validate with the relation gate, evaluate, re-editing rejected edits) on the
selected scenes into ``WORKDIR/<difficulty>``, and the trials are read from its run manifest.
The baselines run on the same scenes; ``lift2d`` reads the perception of each scene's first edit,
and ``grid``, which never sees the edit, runs once per scene for all difficulties.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import tempfile
import time
from pathlib import Path
from typing import Optional

import typer

from .common import bench_group, check_difficulty, die, select_scenes, user_errors


def _table(summary: dict, tasks: dict, title: str) -> "object":
    from rich.table import Table

    cols = [t for t in tasks if any(t in row for row in summary.values())]
    cols += sorted({t for row in summary.values() for t in row} - set(cols) - {"overall"})
    table = Table(title=title)
    table.add_column("Method")
    for t in cols:
        table.add_column(tasks.get(t, t), justify="center")
    table.add_column("Overall", justify="center")
    for method, row in summary.items():
        cells = [f"{row[t][0]}/{row[t][1]}" if t in row else "-" for t in cols]
        table.add_row(method, *cells, f"{row['overall'][0]}/{row['overall'][1]}")
    return table


def register(app: typer.Typer) -> None:
    bench = bench_group(app)

    @bench.command("goal")
    def goal(
        manifest: Path = typer.Option(Path("assets/manifests/goal_benchmark.yaml"), "--manifest",
                                      help="Goal benchmark manifest (YAML)."),
        methods: str = typer.Option("ours,lift2d,grid", "--methods", help="Comma-separated: ours, lift2d, grid."),
        scenes: str = typer.Option("", "--scenes", help="Comma-separated scene ids (default: all goal scenes)."),
        difficulty: str = typer.Option("paper", "--difficulty",
                                       help="Simulated editor's fault rates: paper (about 1 edit in 10 faulty), "
                                            "clean, or both as 'clean,paper' (one table each)."),
        editor_config: Optional[Path] = typer.Option(None, "--editor-config", help="Editor config (YAML)."),
        max_edits: int = typer.Option(3, "--max-edits", min=1, help="Editor calls per scene for ours (as build)."),
        workers: int = typer.Option(1, "--workers", min=1, help="Scenes the build runs at once."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON with per-scene rows instead of the table."),
        workdir: Path | None = typer.Option(None, "--workdir", help="Folder of the builds (WORKDIR/<difficulty>)."),
    ) -> None:
        """Run the goal benchmark and print Table 2 (tasks x methods, successes/trials) per difficulty."""
        from .build import _quiet_console, _with_progress

        _quiet_console()  # before Prefect is imported
        from flows.build import run_build
        from imengine_core.dataset.run_manifest import cell_list, read_run_manifest
        from imengine_core.evaluation.goal_benchmark import (
            METHODS,
            TASKS,
            evaluate_method,
            first_edit,
            ours_from_build,
            per_call,
            prepare_scene,
            rejections,
            summarize,
            written_failing_relation,
        )

        chosen = tuple(m.strip() for m in methods.split(",") if m.strip())
        bad = [m for m in chosen if m not in METHODS]
        if bad or not chosen:
            die(f"--methods: unknown {bad or 'empty list'}; known: {', '.join(METHODS)}")
        levels = [check_difficulty(d.strip()) for d in difficulty.split(",") if d.strip()]
        if not levels:
            die("--difficulty: empty list")
        if editor_config is not None and not editor_config.exists():
            die(f"--editor-config: file not found: {editor_config}")
        t0 = time.perf_counter()
        work = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="imengine-bench-goal-"))
        trials = []
        report: dict = {}
        grid_trials: dict = {}
        with user_errors():
            sel = select_scenes(manifest, "goal", scenes)
            ids = [s.id for s in sel]
            for level in levels:
                out = work / level
                rows: dict[str, dict] = {}
                if "ours" in chosen or "lift2d" in chosen:
                    build = dict(workers=workers, pipeline="goal-generation", ids=ids, difficulty=level,
                                 max_edits=max_edits, editor_config=str(editor_config) if editor_config else None)
                    build_level = functools.partial(run_build, str(manifest), str(out), **build)
                    _with_progress(len(ids), list(ids), str(out), build_level)
                    rows = {r["id"]: r for r in read_run_manifest(out).to_dict("records")}
                mine = []
                for sc in sel:
                    row = rows.get(sc.id, {})
                    folder = out / "scenes" / sc.id
                    edits = cell_list(row.get("edits"))
                    if "ours" in chosen:
                        mine.append(ours_from_build(sc.id, {**row, "edits": edits}, folder))
                    base = [m for m in chosen if m != "ours"]
                    if base:
                        ctx = prepare_scene(sc)
                        if "lift2d" in base:
                            ctx.edit, ctx.edit_error = first_edit(folder, edits)
                        for m in base:
                            # grid never sees the edit: its trial is the same at every difficulty.
                            if m == "grid" and sc.id in grid_trials:
                                mine.append(dataclasses.replace(grid_trials[sc.id], timings=dict(
                                    grid_trials[sc.id].timings)))
                                continue
                            mine.append(evaluate_method(ctx, m))
                            if m == "grid":
                                grid_trials[sc.id] = mine[-1]
                    marks = " ".join(f"{t.method}={'ok' if t.success else 'fail'}" for t in mine if t.scene == sc.id)
                    typer.echo(f"[{level}] {sc.id}: {marks}", err=True)  # progress on stderr, also with --json
                for t in mine:
                    t.timings["difficulty"] = level
                trials.extend(mine)
                ours_rows = [rows[i] for i in ids if i in rows]
                written_failing = written_failing_relation(ours_rows)
                report[level] = {"summary": summarize(mine), "per_call": per_call(mine),
                                 "written_goals_failing_relation": written_failing if "ours" in chosen else None,
                                 "rejected_edits": rejections(ours_rows)}
        wall = time.perf_counter() - t0
        if as_json:
            typer.echo(json.dumps({
                "difficulties": {lv: {"summary": {m: {t: list(v) for t, v in row.items()}
                                                  for m, row in r["summary"].items()},
                                      "per_call": {m: list(v) for m, v in r["per_call"].items()},
                                      "written_goals_failing_relation": r["written_goals_failing_relation"],
                                      "rejected_edits": r["rejected_edits"]}
                                 for lv, r in report.items()},
                "rows": [{**t.to_dict(), "difficulty": t.timings.get("difficulty")} for t in trials],
                "workdir": str(work), "wall_s": round(wall, 2),
            }, indent=2, default=float))
            return
        from rich.console import Console

        console = Console(width=max(Console().width, 130))  # the nine Table 2 columns fit unabridged
        for level, r in report.items():
            console.print(_table(r["summary"], TASKS, f"Goal generation at difficulty '{level}': physically valid "
                                                      "goals satisfying the relation (successes/trials)"))
            for m, (k, n) in r["per_call"].items():
                console.print(f"  {m}: {k}/{n} successes per editor call")
            if r["written_goals_failing_relation"] is not None:
                console.print(f"  ours: {r['written_goals_failing_relation']} written goals fail their relation; "
                              f"rejected edits by stage: {r['rejected_edits'] or 'none'}")
        console.print(f"{len(sel)} scenes, methods {', '.join(chosen)}, difficulties {', '.join(levels)}, "
                      f"wall time {wall:.1f} s; builds in {work}")
