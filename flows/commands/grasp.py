"""``imengine grasp run``: one grasp scene through the build's grasp stages.

The same stages and settings as ``imengine build`` (``tasks.pipeline``'s grasp stages, run in
process by ``tasks.local.run_local``): render, grasp edit, hand perception, physics grasp search,
functional evaluation, the dataset write and the xArm7 + ShadowHand rollout, into
``OUT/scenes/<id>/`` and ``OUT/dataset.zarr``. The grasp benchmark's multi-method trial is
``imengine bench grasp``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from .common import command_group, die, user_errors


def grasp_row(run) -> dict:
    """The figures of ``grasp run`` from a ``LocalRun`` of the grasp stages and the files they wrote."""
    res = run.results
    folder = Path(run.folder)
    record = json.loads((folder / "grasp.json").read_text()) if (folder / "grasp.json").exists() else {}
    evaluation = json.loads((folder / "grasp_evaluation.json").read_text()) \
        if "grasp_evaluate" in res and (folder / "grasp_evaluation.json").exists() else {}
    return {
        "scene": run.scene, "ok": run.ok, "lifted": bool(record.get("ok")),
        "functional": bool(evaluation.get("functional")) if evaluation else None,
        "functional_reason": evaluation.get("reason", ""), "lift_height_m": record.get("lift_height_m"),
        "candidates": record.get("candidates"), "banked": record.get("banked"),
        "arm_hand_ok": "grasp_trajectory" in res, "failed_stage": run.failed_stage or None,
        "reason": run.reason, "seconds": round(run.seconds, 2),
        "stage_seconds": {k: round(v.seconds, 3) for k, v in res.items()}, "folder": str(folder),
    }


def register(app: typer.Typer) -> None:
    grp = command_group(app, "grasp", "Grasp synthesis on single scenes.")

    @grp.command("run")
    def run(
        manifest: Path = typer.Option(..., "--manifest", help="Scene manifest (YAML)."),
        scene: str = typer.Option(..., "--scene", help="Grasp scene id in the manifest."),
        out: Path = typer.Option(..., "--out", help="Output folder (OUT/scenes/<id>/, OUT/dataset.zarr)."),
        depth_config: Optional[Path] = typer.Option(None, "--depth-config", help="Depth backend config (YAML)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    ) -> None:
        """The whole grasp pipeline for one scene: render → edit → perceive → search → functional → write → arm-hand."""
        from flows.build import load_config_file
        from imengine_core.manifest.scene_manifest import load_manifest
        from tasks.local import run_local

        with user_errors():
            s = load_manifest(manifest).scene(scene)
            if s.task != "grasp":
                die(f"scene '{scene}' is a {s.task} scene; use `imengine goal run`")
            config = {"depth_config": load_config_file(str(depth_config) if depth_config else None, "depth")}
            row = grasp_row(run_local(s.model_dump(mode="json"), str(out), config))
        typer.echo(json.dumps(row) if as_json else "\n".join(f"{k:>18}: {v}" for k, v in row.items()))
        if not row["ok"]:
            raise typer.Exit(1)
