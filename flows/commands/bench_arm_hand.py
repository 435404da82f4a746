"""``imengine bench arm-hand``: replay lift rate of validated grasps on the xArm7 + ShadowHand.

The rows and their summary are ``imengine_core.evaluation.arm_hand_benchmark``; this command
selects the scenes and the grasp source (``--grasps DATASET.zarr``, ``--runs DIR``, or geometric
candidates validated here) and prints the table.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from .common import bench_group, die, select_scenes, user_errors


def _table(summary: dict):
    from rich.table import Table

    table = Table(title="Arm-hand replay: validated grasps lifted >= 0.15 m on the xArm7 + ShadowHand")
    for col in ("Category", "Lifted/grasps", "Rate", "Disturbed", "No grasp", "Seconds"):
        table.add_column(col, justify="left" if col == "Category" else "right")
    for cat, c in summary.items():
        table.add_row(cat, f"{c['lifted']}/{c['grasps']}", f"{100 * c['lift_rate']:.1f}%", str(c["disturbed"]),
                      str(c["no_grasp"]), f"{c['seconds']:.1f}")
    return table


def register(app: typer.Typer) -> None:
    bench = bench_group(app)

    @bench.command("arm-hand")
    def arm_hand(
        manifest: Path = typer.Option(Path("assets/manifests/grasp_benchmark.yaml"), "--manifest",
                                      help="Grasp benchmark manifest (YAML)."),
        split: str = typer.Option("test", "--split", help="Manifest split: train, test or all."),
        scenes: str = typer.Option("", "--scenes", help="Comma-separated scene ids (overrides --split)."),
        grasps: Path | None = typer.Option(None, "--grasps",
                                           help="dataset.zarr whose grasps/ rows are replayed (default: a "
                                                "geometric grasp validated here per scene)."),
        runs: Path | None = typer.Option(None, "--runs",
                                         help="Folder of runs (a build, grasp run --out, or bench grasp --workdir): "
                                              "the banked grasps in their grasp.json are replayed."),
        n_candidates: int = typer.Option(96, "--candidates", min=1,
                                         help="Most geometric candidates rolled out per scene (without --grasps)."),
        threads: int = typer.Option(2, "--threads", min=1, help="Floating-hand rollout threads."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON with per-scene rows instead of the table."),
    ) -> None:
        """Replay validated grasps on the xArm7 + ShadowHand; print the lift rate per category."""
        from imengine_core.dataset.grasps import read_grasps
        from imengine_core.evaluation.arm_hand_benchmark import arm_hand_scene_row, summarize
        from imengine_core.robots.shadow_hand import load_shadow_hand
        from imengine_core.robots.xarm7 import load_xarm7

        t0 = time.perf_counter()
        rows = []
        with user_errors():
            sel = select_scenes(manifest, "grasp", scenes, split)
            if grasps is not None and not Path(grasps).is_dir():
                die(f"--grasps: no dataset at {grasps}")
            if runs is not None and not Path(runs).is_dir():
                die(f"--runs: no folder {runs}")
            if runs is not None and grasps is not None:
                die("--runs and --grasps: give one")
            table = read_grasps(grasps) if grasps is not None else None
            hand, robot = load_shadow_hand(), load_xarm7()
            for sc in sel:
                r = arm_hand_scene_row(sc, table, n_candidates, threads, hand, robot, runs)
                rows.append(r)
                if not as_json:
                    mark = "lift" if r["lifted"] else f"{r['failed_step']}: {r['reason']}"
                    typer.echo(f"{sc.id}: {mark} ({r['seconds']:.1f} s)", err=True)
        summary = summarize(rows)
        wall = time.perf_counter() - t0
        if as_json:
            typer.echo(json.dumps({"summary": summary, "rows": rows, "wall_s": round(wall, 2)}, indent=2,
                                  default=float))
            return
        from rich.console import Console

        console = Console(width=max(Console().width, 100))
        console.print(_table(summary))
        console.print(f"{len(sel)} scenes, wall time {wall:.1f} s")
