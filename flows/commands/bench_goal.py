"""``imengine bench goal``: the goal benchmark (paper: Table 2), ours against the baselines."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from .common import die, user_errors, bench_group


def _table(summary: dict, tasks: dict) -> "object":
    from rich.table import Table

    cols = [t for t in tasks if any(t in row for row in summary.values())]
    cols += sorted({t for row in summary.values() for t in row} - set(cols) - {"overall"})
    table = Table(title="Goal generation: physically valid goals satisfying the relation (successes/trials)")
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
        as_json: bool = typer.Option(False, "--json", help="Print JSON with per-scene rows instead of the table."),
        workdir: Path | None = typer.Option(None, "--workdir", help="Folder for the editor's sealed records."),
    ) -> None:
        """Run the goal benchmark and print Table 2 (tasks x methods, successes/trials)."""
        from imengine_core.dataset.scene_manifest import load_manifest
        from imengine_core.evaluation.goal_benchmark import METHODS, TASKS, evaluate_scene, summarize

        chosen = tuple(m.strip() for m in methods.split(",") if m.strip())
        bad = [m for m in chosen if m not in METHODS]
        if bad or not chosen:
            die(f"--methods: unknown {bad or 'empty list'}; known: {', '.join(METHODS)}")
        t0 = time.perf_counter()
        with user_errors():
            man = load_manifest(manifest)
            if scenes:
                ids = [s.strip() for s in scenes.split(",") if s.strip()]
                sel = [man.scene(i) for i in ids]
            else:
                sel = [s for s in man.scenes if s.task == "goal"]
            trials = []
            for sc in sel:
                rows = evaluate_scene(sc, chosen, workdir=workdir)
                trials.extend(rows)
                marks = " ".join(f"{r.method}={'ok' if r.success else 'fail'}" for r in rows)
                typer.echo(f"{sc.id}: {marks}", err=True)  # progress on stderr, also with --json
        summary = summarize(trials)
        wall = time.perf_counter() - t0
        if as_json:
            typer.echo(json.dumps({
                "summary": {m: {t: list(v) for t, v in row.items()} for m, row in summary.items()},
                "rows": [t.to_dict() for t in trials],
                "wall_s": round(wall, 2),
            }, indent=2, default=float))
            return
        from rich.console import Console

        console = Console(width=max(Console().width, 130))  # the nine Table 2 columns fit unabridged
        console.print(_table(summary, TASKS))
        console.print(f"{len(sel)} scenes, methods {', '.join(chosen)}, wall time {wall:.1f} s")
