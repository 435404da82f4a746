"""``imengine goal perceive|run`` (one scene) and ``imengine bench perception`` (a manifest)."""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Optional

import typer

from .common import bench_group, check_difficulty, die, select_scenes, user_errors

PERCEPTION_STAGES = ("render", "edit", "perceive", "evaluate")


def _config(editor_config: Optional[Path], depth_config: Optional[Path], difficulty: Optional[str] = None,
            max_edits: int = 1) -> dict:
    from flows.build import load_config_file
    from imengine_core.edit.config import with_difficulty

    editor = load_config_file(str(editor_config) if editor_config else None, "editor")
    return {"editor": None, "editor_config": with_difficulty(editor, check_difficulty(difficulty)),
            "depth_config": load_config_file(str(depth_config) if depth_config else None, "depth"),
            "max_edits": max_edits}


def _scene(manifest: Path, scene_id: str) -> dict:
    from imengine_core.manifest.scene_manifest import load_manifest

    s = load_manifest(manifest).scene(scene_id)
    if s.task != "goal":
        die(f"scene '{scene_id}' is a {s.task} scene; use `imengine grasp run`")
    return s.model_dump(mode="json")


def perceive_one(scene: dict, out: str, config: dict) -> dict:
    """render → edit → perceive → evaluate of one scene; the figures of ``goal perceive``."""
    from imengine_core.evaluation.goal_metrics import PERCEPTION_FIGURES
    from imengine_core.perception.search_pool import start_helpers
    from tasks.local import run_local

    start_helpers()  # the pose search's helper processes import while the scene is rendered and edited
    run = run_local(scene, out, config, only=PERCEPTION_STAGES)
    m = run.results.get("evaluate").metrics if "evaluate" in run.results else {}
    pose = run.folder / "pose.json"
    provider = json.loads(pose.read_text())["provider"] if pose.exists() and run.ok else None
    row = {"scene": scene["id"], "ok": run.ok, "failed_stage": run.failed_stage, "reason": run.reason,
           **{k: m.get(k) for k in PERCEPTION_FIGURES}, "provider": provider,
           "seconds": run.results["perceive"].seconds if "perceive" in run.results else None,
           "seconds_total": run.seconds, "folder": str(run.folder)}
    return row


def register(app: typer.Typer) -> None:
    goal = typer.Typer(help="Goal generation for one scene.", no_args_is_help=True)
    app.add_typer(goal, name="goal")

    @goal.command("perceive")
    def perceive(
        manifest: Path = typer.Option(..., "--manifest", help="Scene manifest (YAML)."),
        scene: str = typer.Option(..., "--scene", help="Scene id."),
        out: Path = typer.Option(..., "--out", help="Output folder (files go to OUT/scenes/<id>/)."),
        editor_config: Optional[Path] = typer.Option(None, "--editor-config", help="Editor config (YAML)."),
        depth_config: Optional[Path] = typer.Option(None, "--depth-config", help="Depth backend config (YAML)."),
        difficulty: Optional[str] = typer.Option(None, "--difficulty", help="Simulated editor's fault rates: "
                                                 "clean (default) | paper."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    ):
        """Render, edit and perceive one goal scene; report pose, mask and depth errors against the depicted goal."""
        with user_errors():
            row = perceive_one(_scene(manifest, scene), str(out), _config(editor_config, depth_config, difficulty))
        if as_json:
            typer.echo(json.dumps(row))
        else:
            for k, v in row.items():
                typer.echo(f"{k:>24}: {v}")
        if not row["ok"]:
            raise typer.Exit(1)

    @goal.command("run")
    def run(
        manifest: Path = typer.Option(..., "--manifest", help="Scene manifest (YAML)."),
        scene: str = typer.Option(..., "--scene", help="Scene id."),
        out: Path = typer.Option(..., "--out", help="Output folder (OUT/scenes/<id>/, OUT/dataset.zarr)."),
        editor_config: Optional[Path] = typer.Option(None, "--editor-config", help="Editor config (YAML)."),
        depth_config: Optional[Path] = typer.Option(None, "--depth-config", help="Depth backend config (YAML)."),
        difficulty: Optional[str] = typer.Option(None, "--difficulty", help="Simulated editor's fault rates: "
                                                 "clean (default) | paper."),
        max_edits: int = typer.Option(3, "--max-edits", min=1, help="Editor calls (a rejected edit is asked again)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    ):
        """The whole goal pipeline for one scene: render → edit → perceive → validate → trajectory → episode."""
        from imengine_core.evaluation.goal_metrics import PERCEPTION_FIGURES
        from imengine_core.perception.search_pool import start_helpers
        from tasks.local import run_local

        start_helpers()  # the pose search's helper processes import while the scene is rendered and edited
        with user_errors():
            r = run_local(_scene(manifest, scene), str(out),
                          _config(editor_config, depth_config, difficulty, max_edits))
        res = r.results
        val = res["validate"].metrics if "validate" in res else {}
        ev = res["evaluate"].metrics if "evaluate" in res else {}
        row = {
            "scene": scene, "success": r.ok and bool(ev.get("relation_ok")),
            "relation_ok": bool(ev["relation_ok"]) if "relation_ok" in ev else None,
            "validated": "validate" in res, "trajectory_ok": "trajectory" in res,
            "failed_stage": r.failed_stage, "reason": r.reason,
            "translation_drift_mm": val.get("translation_drift_mm"),
            "rotation_drift_deg": val.get("rotation_drift_deg"),
            "candidates": val.get("candidates"), "edit_calls": r.edit_calls, "edits": r.edits,
            "seconds": r.seconds, "stage_seconds": {k: v.seconds for k, v in res.items()},
            **{k: ev.get(k) for k in PERCEPTION_FIGURES if k in ev},
        }
        typer.echo(json.dumps(row) if as_json else "\n".join(f"{k:>22}: {v}" for k, v in row.items()))
        if not r.ok:
            raise typer.Exit(1)

    bench = bench_group(app)

    @bench.command("perception")
    def bench_perception(
        manifest: Path = typer.Option(Path("assets/manifests/goal_benchmark.yaml"), "--manifest"),
        out: Path = typer.Option(Path("data/bench-perception"), "--out", help="Work folder."),
        scenes: Optional[str] = typer.Option(None, "--scenes",
                                             help="Comma-separated scene ids (default: all goal scenes)."),
        editor_config: Optional[Path] = typer.Option(None, "--editor-config"),
        depth_config: Optional[Path] = typer.Option(None, "--depth-config"),
        difficulty: str = typer.Option("paper", "--difficulty", help="Simulated editor's fault rates: paper | clean."),
        workers: int = typer.Option(1, "--workers", help="Scenes in parallel (processes); each perceives with its "
                                                         "share of the cores."),
        as_json: bool = typer.Option(False, "--json"),
    ):
        """Perception accuracy per task and overall: medians and 90th percentiles, time per scene.

        One scene at a time by default, its pose search on all cores: ``s / scene`` is then the time a
        scene's perception takes on this machine. ``--workers 2`` perceives two at once, each on one core.
        """
        from rich.console import Console
        from rich.progress import track
        from rich.table import Table

        from imengine_core.evaluation.goal_metrics import perception_summary

        with user_errors():
            todo = [s.model_dump(mode="json") for s in select_scenes(manifest, "goal", scenes or "")]
            config = _config(editor_config, depth_config, difficulty)
        from flows.settings import shared_cores

        rows = []
        with shared_cores(workers), ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
            futs = [pool.submit(perceive_one, s, str(out), config) for s in todo]
            for f in track(futs, description="perception", transient=True):
                rows.append(f.result())
        summary = perception_summary(rows)
        if as_json:
            typer.echo(json.dumps({"summary": summary, "scenes": rows}))
            return
        t = Table("task", "n", "failed", "rot med / p90 [deg]", "trans med / p90 [mm]", "IoU med",
                  "depth MAE med [mm]", "s / scene", title=f"Goal perception at difficulty '{difficulty}'")
        f = lambda s: "-" if s["median"] is None else f"{s['median']:.2f} / {s['p90']:.2f}"  # noqa: E731
        for g, s in summary.items():
            t.add_row(g, str(s["scenes"]), str(s["failed"]), f(s["rotation_error_deg"]), f(s["translation_error_mm"]),
                      "-" if s["mask_iou"]["median"] is None else f"{s['mask_iou']['median']:.3f}",
                      ("-" if s["depth_alignment_mae_mm"]["median"] is None
                       else f"{s['depth_alignment_mae_mm']['median']:.1f}"),
                      "-" if s["seconds"]["median"] is None else f"{s['seconds']['median']:.2f}")
        Console().print(t)
        for r in rows:
            if not r["ok"]:
                typer.echo(f"{r['scene']}: failed at {r['failed_stage']}: {r['reason'][:200]}")
