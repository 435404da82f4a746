"""``imengine bench validation``: goal physics validation throughput and its success ceiling."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from .common import bench_group, select_scenes, user_errors


def register(app: typer.Typer) -> None:
    bench = bench_group(app)

    @bench.command("validation")
    def validation(
        manifest: Path = typer.Option(Path("assets/manifests/goal_benchmark.yaml"), "--manifest",
                                      help="Goal benchmark manifest (YAML)."),
        scenes: str = typer.Option("", "--scenes", help="Comma-separated scene ids (default: all goal scenes)."),
        candidates: int = typer.Option(64, "--candidates", help="Candidates per round."),
        rounds: int = typer.Option(3, "--refine-rounds", help="Further rounds when a round accepts nothing."),
        threads: int = typer.Option(2, "--threads", help="Rollout threads."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON rows instead of the table."),
    ) -> None:
        """Validate each scene's depicted goal: candidates/s vs raw mj_step/s, and the success ceiling."""
        from imengine_core.evaluation.validation_bench import bench_scene
        from imengine_core.physics.goal_validation import GoalValidationSettings

        settings = GoalValidationSettings(n_candidates=candidates, refine_rounds=rounds, threads=threads)
        t0 = time.perf_counter()
        with user_errors():
            sel = select_scenes(manifest, "goal", scenes)
            rows = []
            for sc in sel:
                rows.append(bench_scene(sc, settings))
                if not as_json:
                    r = rows[-1]
                    typer.echo(f"{r.scene}: {'ok' if r.ok and r.relation_ok else 'fail'} "
                               f"{r.candidates_per_s:.0f} cand/s", err=True)
        wall = time.perf_counter() - t0
        n_ok = sum(bool(r.ok and r.relation_ok) for r in rows)
        if as_json:
            typer.echo(json.dumps({"rows": [r.to_dict() for r in rows], "success": [n_ok, len(rows)],
                                   "wall_s": round(wall, 2)}, indent=2))
            return
        from rich.console import Console
        from rich.table import Table

        table = Table(title="Goal physics validation of the depicted pose (the perfect-perception ceiling)")
        for c in ("scene", "depicted err [mm/deg]", "valid", "relation", "accepted/cand", "rounds",
                  "first 64 [s]", "total [s]", "cand/s", "mj_step/s", "steps/cand"):
            table.add_column(c, justify="right")
        for r in rows:
            table.add_row(r.scene, f"{r.depicted_error_mm:.1f} / {r.depicted_error_deg:.1f}", str(r.ok),
                          str(r.relation_ok), f"{r.accepted}/{r.candidates}", str(r.rounds),
                          f"{r.first_round_seconds:.2f}", f"{r.seconds:.2f}", f"{r.candidates_per_s:.0f}",
                          f"{r.mj_step_per_s:.0f}", str(r.steps_per_candidate))
        console = Console(width=max(Console().width, 140))
        console.print(table)
        console.print(f"{n_ok}/{len(rows)} valid with the relation holding; wall time {wall:.1f} s")
