"""``imengine bench grasp``: the grasp benchmark (paper: Table 1), ours against the baselines.

The trials and their summary are ``imengine_core.evaluation.grasp_benchmark``; this command
selects the scenes, runs a trial of each and prints the table (or ``--json``: per-scene rows,
``rows[i].methods[m]``, with each failed trial's ``failed_stage`` and ``reason``).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import typer

from .common import bench_group, die, select_scenes, user_errors


def _table(summary: dict, cats: list[str]):
    from rich.table import Table

    table = Table(title="Grasp synthesis: lift success (Lift.) and functional grasps (Func.), successes/trials")
    table.add_column("Method")
    for c in cats + ["overall"]:
        table.add_column(f"{c}\nLift.", justify="center")
        table.add_column("Func.", justify="center")
    table.add_column("cand/s", justify="right")
    table.add_column("errors", justify="right")
    for m, row in summary.items():
        cells = []
        for c in cats + ["overall"]:
            cell = row.get(c)
            cells += [f"{cell['lift'][0]}/{cell['lift'][1]}", f"{cell['func'][0]}/{cell['func'][1]}"] if cell \
                else ["-", "-"]
        table.add_row(m, *cells, f"{row['candidates_per_s']:.1f}", str(row.get("errors", 0)))
    return table


def register(app: typer.Typer) -> None:
    bench = bench_group(app)

    @bench.command("grasp")
    def grasp(
        manifest: Path = typer.Option(Path("assets/manifests/grasp_benchmark.yaml"), "--manifest",
                                      help="Grasp benchmark manifest (YAML)."),
        methods: str = typer.Option("ours,direct,geometric", "--methods",
                                    help="Comma-separated: ours, ours-nodesc (ours without the described "
                                         "contact regions), direct, geometric."),
        split: str = typer.Option("test", "--split", help="Manifest split: train, test or all."),
        scenes: str = typer.Option("", "--scenes", help="Comma-separated scene ids (overrides --split)."),
        n_envs: int = typer.Option(24, "--envs", min=2, help="Candidates per search iteration."),
        n_iters: int = typer.Option(6, "--iters", min=1, help="Search iterations."),
        threads: int = typer.Option(2, "--threads", min=1, help="Rollout threads."),
        width: int = typer.Option(1200, "--width", min=64, help="Image width [px]."),
        height: int = typer.Option(896, "--height", min=64, help="Image height [px]."),
        workdir: Path | None = typer.Option(None, "--workdir", help="Folder for per-scene outputs and records."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON with per-scene rows instead of the table."),
    ) -> None:
        """Run the grasp benchmark and print Table 1 (categories x methods, Lift. and Func.)."""
        from imengine_core.evaluation.grasp_benchmark import CATEGORIES, fill_missing, grasp_trial, marks, summarize
        from imengine_core.physics.grasp_pipeline import METHODS

        chosen = tuple(m.strip() for m in methods.split(",") if m.strip())
        bad = [m for m in chosen if m not in METHODS]
        if bad or not chosen:
            die(f"--methods: unknown {bad or 'empty list'}; known: {', '.join(METHODS)}")
        t0 = time.perf_counter()
        work = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="imengine-bench-grasp-"))
        rows = []
        with user_errors():
            sel = select_scenes(manifest, "grasp", scenes, split)
            for sc in sel:
                try:
                    r = grasp_trial(manifest, sc.id, work / sc.id, width, height, n_envs, n_iters, threads,
                                    methods=chosen)
                except Exception as e:  # noqa: BLE001 — a scene's failure is a failed trial of every method, not the end
                    r = {"scene": sc.id, "category": sc.grasp_category, "failed_stage": "setup",
                         "reason": f"{type(e).__name__}: {e}", "methods": {}, "timings_s": {}, "seconds": 0.0}
                rows.append(fill_missing(r, chosen))
                if not as_json:
                    typer.echo(f"{sc.id}: {marks(r)}", err=True)
        summary = summarize(rows, chosen)
        wall = time.perf_counter() - t0
        if as_json:
            keep = ("scene", "category", "failed_stage", "reason", "methods", "timings_s", "seconds")
            typer.echo(json.dumps({"summary": summary, "rows": [{k: r.get(k) for k in keep} for r in rows],
                                   "wall_s": round(wall, 2)}, indent=2, default=float))
            return
        from rich.console import Console

        cats = [c for c in CATEGORIES if any(c in row for row in summary.values())]
        console = Console(width=max(Console().width, 160))
        console.print(_table(summary, cats))
        console.print(f"{len(sel)} scenes, methods {', '.join(chosen)}, wall time {wall:.1f} s")
