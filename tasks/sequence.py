"""The order a scene's stages run in, with re-editing: one loop for the flow and for local runs.

``run_stages`` calls the stages in pipeline order and stops at the first failure. From the
pipeline's re-edit stage on (``Stage.reedit``: the edit), an ``EditRejected`` error (anchor
changed, no physically valid goal, relation not satisfied) asks the editor again with the
same prompt and the next seed, up to ``max_edits`` editor calls. Each rejected call is
recorded in ``OUT/scenes/<id>/edits.json`` (so a rerun resumes after it, and never asks
for it again) and its files are moved to ``attempts/<k>/`` of the scene's folder and of
its sealed-record folder. How a stage is called is the caller's: a Prefect task call with
caching in ``flows/build.py``, the plain function in ``tasks/local.py``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from imengine_core.atomic import atomic_write_json
from imengine_core.errors import EditRejected

from .common import Stage, StageResult, evaluation_dir, stage_config

EDITS_FILE = "edits.json"
ATTEMPTS_DIR = "attempts"
REASON_MAX_CHARS = 500

# Calls one stage with its keyword arguments; returns its result or raises what it raised.
StageCall = Callable[[Stage, dict[str, Any]], StageResult]


def failure_reason(exc: BaseException | None, message: str | None = None) -> str:
    """``<Error type>: <message>`` on one line, at most ``REASON_MAX_CHARS``."""
    text = f"{type(exc).__name__}: {exc}" if exc is not None else (message or "failed")
    return text.strip().replace("\n", " ")[:REASON_MAX_CHARS]


def read_edits(folder: str | Path) -> list[dict]:
    """The scene's rejected editor calls so far (``edits.json``), oldest first."""
    path = Path(folder) / EDITS_FILE
    return json.loads(path.read_text()) if path.exists() else []


def archive_attempt(folder: Path, attempt: int, since: float, names: set[str]) -> None:
    """Moves what a rejected edit left (files modified since ``since``, and ``names``) to
    ``attempts/<k>/``, and its sealed record to ``OUT/evaluation/<id>/attempts/<k>/``: kept
    for people to look at, out of the next attempt's way."""
    for base in (folder, evaluation_dir(folder)):
        if not base.is_dir():
            continue
        dest = base / ATTEMPTS_DIR / str(attempt)
        for f in base.iterdir():
            if f.is_file() and f.name != EDITS_FILE and (f.name in names or f.stat().st_mtime >= since):
                dest.mkdir(parents=True, exist_ok=True)
                f.replace(dest / f.name)


@dataclass
class SceneRun:
    """What ``run_stages`` did for one scene.

    Attributes:
        results: the results of the stages that completed (of the standing edit).
        failed_stage: the stage that ended the scene (empty on success).
        reason: why (empty on success).
        edits: every editor call: the rejected ones (``attempt``, ``stage``, ``reason``), then the
            one that stands (``reason`` ``accepted``, or the failure that ended the scene after it).
            Empty for pipelines without re-edit.
        edit_calls: editor calls of the scene, earlier runs' rejected ones included.
        edits_rejected: how many of them were rejected.
    """

    results: dict[str, StageResult] = field(default_factory=dict)
    failed_stage: str = ""
    reason: str = ""
    edits: list[dict] = field(default_factory=list)
    edit_calls: int = 0
    edits_rejected: int = 0

    @property
    def ok(self) -> bool:
        return not self.failed_stage


def run_stages(scene: dict, folder: str | Path, stages: tuple[Stage, ...], config: dict, call: StageCall,
               fresh: bool = False) -> SceneRun:
    """Runs ``stages`` of ``scene`` in order into ``folder``, re-editing rejected edits.

    Args:
        scene: the scene's manifest entry.
        folder: the scene folder ``OUT/scenes/<id>``.
        stages: the stages, in order.
        config: build options (stage config keys, and ``max_edits``: editor calls allowed, default 1).
        call: runs one stage (returns its result, raises its error).
        fresh: forget earlier rejected edits (a rebuild from scratch).
    """
    folder = Path(folder)
    restart = next((i for i, st in enumerate(stages) if st.reedit), None)
    max_edits = max(1, int(config.get("max_edits") or 1))
    if fresh:
        (folder / EDITS_FILE).unlink(missing_ok=True)
    rejected = read_edits(folder) if restart is not None else []
    attempt, started, reached = len(rejected), time.time(), False
    run = SceneRun()
    i = 0
    while i < len(stages):
        stage = stages[i]
        if i == restart:
            if attempt >= max_edits:
                last = rejected[-1]["reason"] if rejected else "no editor call allowed"
                run.failed_stage = rejected[-1]["stage"] if rejected else stage.name
                run.reason = failure_reason(None, f"{attempt} of {max_edits} edits rejected; last: {last}")
                break
            started = time.time()
        kwargs = dict(scene=scene, scene_dir=str(folder), upstream=dict(run.results), **stage_config(stage, config))
        if stage.reedit:
            kwargs["attempt"] = attempt
            reached = True
        try:
            res = call(stage, kwargs)
        except Exception as exc:  # noqa: BLE001 — a stage failure is the scene's outcome
            if restart is not None and i >= restart and isinstance(exc, EditRejected):
                names = {p for st in stages[restart:i] if st.name in run.results
                         for p in run.results[st.name].artifacts.values()}
                rejected.append({"attempt": attempt, "stage": stage.name, "reason": failure_reason(exc)})
                archive_attempt(folder, attempt, started, names)
                atomic_write_json(folder / EDITS_FILE, rejected)
                attempt, reached = attempt + 1, False
                for st in stages[restart:]:
                    run.results.pop(st.name, None)
                i = restart
                continue
            run.failed_stage, run.reason = stage.name, failure_reason(exc)
            break
        run.results[stage.name] = res
        i += 1
    if restart is not None:
        standing = ([{"attempt": attempt, "stage": run.failed_stage, "reason": run.reason or "accepted"}]
                    if reached else [])
        run.edits = list(rejected) + standing
        run.edit_calls = len(rejected) + int(reached)
        run.edits_rejected = len(rejected)
    return run
