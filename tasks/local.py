"""Running stages in-process without Prefect (single-scene commands and benchmarks).

The same stage functions as the flows (``task.fn``), in order, stopping at the
first failure, which is returned as data like the flow records it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from .common import StageResult, get_pipeline, scene_dir, stage_config


@dataclass
class LocalRun:
    """Outcome of ``run_local``: per-stage results, and the failing stage with its reason."""

    scene: str
    folder: Path
    results: dict[str, StageResult] = field(default_factory=dict)
    failed_stage: str = ""
    reason: str = ""
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failed_stage


def run_local(scene: dict, out: str | Path, config: dict | None = None, only: tuple[str, ...] | None = None,
              pipeline: str = "default") -> LocalRun:
    """Runs the scene's stages (or those named in ``only``, in pipeline order) into ``OUT/scenes/<id>``."""
    folder = scene_dir(out, scene["id"])
    folder.mkdir(parents=True, exist_ok=True)
    run = LocalRun(scene["id"], folder)
    t0 = time.perf_counter()
    for stage in get_pipeline(pipeline)[scene["task"]]:
        if only is not None and stage.name not in only:
            continue
        try:
            run.results[stage.name] = stage.task.fn(scene=scene, scene_dir=str(folder), upstream=run.results,
                                                    **stage_config(stage, config or {}))
        except Exception as e:  # noqa: BLE001 — a stage failure is the run's outcome
            run.failed_stage, run.reason = stage.name, f"{type(e).__name__}: {e}".replace("\n", " ")
            break
    run.seconds = time.perf_counter() - t0
    return run
