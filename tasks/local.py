"""Running stages in-process without Prefect (single-scene commands and benchmarks).

The same stage functions as the flows (``task.fn``), in the same loop
(``sequence.run_stages``: stops at the first failure, re-edits rejected edits),
the outcome returned as data like the flow records it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from .common import StageResult, get_pipeline, scene_dir
from .sequence import run_stages


@dataclass
class LocalRun:
    """Outcome of ``run_local``: per-stage results, the failing stage with its reason, the editor calls."""

    scene: str
    folder: Path
    results: dict[str, StageResult] = field(default_factory=dict)
    failed_stage: str = ""
    reason: str = ""
    seconds: float = 0.0
    edits: list[dict] = field(default_factory=list)
    edit_calls: int = 0

    @property
    def ok(self) -> bool:
        return not self.failed_stage


def run_local(scene: dict, out: str | Path, config: dict | None = None, only: tuple[str, ...] | None = None,
              pipeline: str = "default") -> LocalRun:
    """Runs the scene's stages (or those named in ``only``, in pipeline order) into ``OUT/scenes/<id>``,
    re-editing as the flow does (``config["max_edits"]``)."""
    folder = scene_dir(out, scene["id"])
    folder.mkdir(parents=True, exist_ok=True)
    stages = tuple(st for st in get_pipeline(pipeline)[scene["task"]] if only is None or st.name in only)
    t0 = time.perf_counter()
    res = run_stages(scene, folder, stages, config or {}, lambda stage, kwargs: stage.task.fn(**kwargs))
    return LocalRun(scene["id"], folder, res.results, res.failed_stage, res.reason, time.perf_counter() - t0,
                    res.edits, res.edit_calls)
