"""``build_dataset``: run every scene of a manifest through the pipeline into ``OUT``.

Each scene runs as one ``process_scene`` task that calls the stage tasks in order
(each cached on its inputs and source, results persisted in ``OUT/.prefect-results``);
scenes run concurrently on the task runner (threads by default, or a Dask cluster).
A failing stage ends its scene, not the build: the scene's row in
``OUT/manifest.parquet`` says ``failed``, which stage and why.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any, Literal

from . import settings  # Prefect environment defaults before Prefect starts

# isort: split

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.cache_policies import NO_CACHE
from prefect.futures import as_completed
from prefect.task_runners import ThreadPoolTaskRunner
from prefect.transactions import CommitMode, transaction

from imengine_core.atomic import atomic_write_json
from imengine_core.dataset.report import scene_markdown
from imengine_core.dataset.run_manifest import read_run_manifest, upsert_rows
from imengine_core.edit.config import with_difficulty
from imengine_core.errors import ImEngineError
from imengine_core.manifest.scene_manifest import Manifest, Scene, load_manifest
from tasks.common import (
    StageResult,
    code_version,
    get_pipeline,
    remove_stale_temp_files,
    save_result_storage,
    scene_dir,
)
from tasks.sequence import run_stages

from .ui_server import report_to_ui_server

Runner = Literal["thread", "dask"]
BUILD_FILE = "build.json"


def load_config_file(path: str | None, kind: str) -> dict | None:
    """Reads and validates a YAML config; stages get its content, so that an edited file
    (same path, new values) changes their cache keys."""
    if path is None:
        return None
    import yaml

    from imengine_core.edit.config import load_editor_config
    from imengine_core.perception.depth import DepthConfig

    p = Path(path)
    if not p.exists():
        raise ImEngineError(f"--{kind}-config: file not found: {p}")
    if kind == "editor":
        load_editor_config(p)  # raises naming the bad key
    else:
        DepthConfig.from_yaml(p)
    return yaml.safe_load(p.read_text()) or {}


def scene_hash(scene: Scene) -> str:
    """Hash of a scene's manifest entry [16 hex digits]."""
    blob = json.dumps(scene.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def make_task_runner(runner: Runner = "thread", workers: int = 2):
    """The task runner: a thread pool of ``workers``, or a Dask ``LocalCluster`` of ``workers`` processes."""
    if workers < 1:
        raise ImEngineError(f"workers must be >= 1, got {workers}")
    if runner == "thread":
        return ThreadPoolTaskRunner(max_workers=workers)
    if runner == "dask":
        try:
            from prefect_dask import DaskTaskRunner
        except ImportError:
            raise ImEngineError("runner 'dask' needs prefect-dask: pip install prefect-dask==0.3.7") from None
        return DaskTaskRunner(
            cluster_class="distributed.LocalCluster",
            cluster_kwargs={"n_workers": workers, "threads_per_worker": 1, "dashboard_address": None},
        )
    raise ImEngineError(f"unknown runner '{runner}'; choose thread or dask")


class StageFailed(Exception):
    """A stage's state is not completed and carries no exception (its message is the reason)."""


@task(name="process-scene", cache_policy=NO_CACHE, persist_result=False)
def process_scene(
    scene: dict, out: str, pipeline: str, config: dict, version: str, storage: str, refresh: bool = False
) -> dict:
    """Runs the stages of one scene in order (``tasks/sequence.run_stages``: with re-editing);
    a failure is returned as data, not raised.

    Returns:
        The scene's run-manifest row, plus ``computed`` and ``cached`` (stage names).
    """
    sid, kind = scene["id"], scene["task"]
    folder = scene_dir(out, sid)
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(folder)
    computed, cached = [], []

    def call(stage, kwargs: dict) -> StageResult:
        task_ = stage.task.with_options(result_storage=storage, refresh_cache=refresh or None)
        # Stages run nested in this task, whose transaction would hold their cache records
        # until the whole scene ends; committing each stage at once keeps finished
        # stages cached even when a later one fails or the run is killed.
        with transaction(commit_mode=CommitMode.EAGER):
            state = task_(**kwargs, return_state=True)
        if state.is_completed() and state.name == "Cached" and state.result().missing(folder):
            # The cache remembers files that are gone: compute them again.
            with transaction(commit_mode=CommitMode.EAGER):
                state = task_.with_options(refresh_cache=True)(**kwargs, return_state=True)
        if not state.is_completed():
            state.result()  # raises the stage's own error, which becomes the scene's reason
            raise StageFailed(state.message or "failed")
        (cached if state.name == "Cached" else computed).append(stage.name)
        return state.result()

    run = run_stages(scene, folder, get_pipeline(pipeline)[kind], config, call, fresh=refresh)
    row: dict[str, Any] = {"id": sid, "task": kind, "scene_dir": str(folder), "code_version": version,
                           "status": "succeeded" if run.ok else "failed",
                           "failed_stage": run.failed_stage, "reason": run.reason}
    for name, res in run.results.items():
        row[f"{name}_seconds"] = res.seconds
        row.update({f"{name}_{k}": v for k, v in res.metrics.items()})
    if run.edits:
        row.update(edit_calls=run.edit_calls, edits_rejected=run.edits_rejected, edits=run.edits)
    row["artifacts"] = {name: r.artifacts for name, r in run.results.items()}
    publish_scene_artifact(sid, kind, folder, row)
    return {**row, "computed": computed, "cached": cached}


def artifact_key(scene_id: str) -> str:
    """The Prefect artifact key of a scene's pictures (lowercase letters, digits and dashes)."""
    return "scene-" + re.sub(r"[^a-z0-9]+", "-", scene_id.lower()).strip("-")


def publish_scene_artifact(scene_id: str, kind: str, folder: Path, row: dict) -> None:
    """The scene's pictures (original, edited, estimate, validated…) as a Markdown artifact of its run."""
    try:
        markdown = scene_markdown(scene_id, kind, folder, status=row.get("status", ""),
                                  failed_stage=row.get("failed_stage", ""), reason=row.get("reason", ""))
        create_markdown_artifact(key=artifact_key(scene_id), markdown=markdown,
                                 description=f"{scene_id}: {row.get('status', '')}")
    except Exception as e:  # noqa: BLE001 — a picture for people must never fail the scene it shows
        get_run_logger().warning("scene %s: no artifact of its pictures (%s: %s)", scene_id, type(e).__name__, e)


def _pending_rows(scenes: list[Scene], out: str) -> list[dict]:
    """Rows to mark ``pending``: scenes not yet recorded as succeeded for this exact entry."""
    df = read_run_manifest(out)
    recorded = {r["id"]: r for r in df.to_dict("records")}
    done = {
        s.id for s in scenes
        if s.id in recorded and recorded[s.id]["status"] == "succeeded"
        and recorded[s.id]["scene_hash"] == scene_hash(s)
    }
    return [
        {"id": s.id, "task": s.task, "status": "pending", "failed_stage": "", "reason": "",
         "scene_hash": scene_hash(s), "spec": s.model_dump_json(), "scene_dir": str(scene_dir(out, s.id))}
        for s in scenes if s.id not in done
    ]


def _by_id(scenes: list[Scene]) -> dict[str, Scene]:
    return {s.id: s for s in scenes}


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return None if v is None or v != v else v  # pandas NA / NaN -> None


def publish_artifacts(out: str, ids: list[str], title: str) -> dict[str, int]:
    """Markdown summary and a table of the run manifest, shown by the Prefect UI; returns the counts."""
    df = read_run_manifest(out)
    counts = {s: int((df["status"] == s).sum()) for s in ("succeeded", "failed", "pending")}
    this = df[df["id"].isin(ids)]
    lines = [f"# {title}", "", f"Output: `{out}`", "",
             "| status | scenes |", "| --- | --- |", *[f"| {k} | {v} |" for k, v in counts.items()]]
    failed = this[this["status"] == "failed"]
    if len(failed):
        lines += ["", "## Failed scenes", "", "| id | stage | reason |", "| --- | --- | --- |"]
        lines += [f"| {r.id} | {r.failed_stage} | {str(r.reason).replace('|', '/')} |" for r in failed.itertuples()]
    create_markdown_artifact(key="build-summary", markdown="\n".join(lines), description=title)
    cols = [c for c in df.columns if c not in ("spec", "artifacts")]
    table = [{k: _jsonable(v) for k, v in rec.items()} for rec in df[cols].to_dict("records")]
    create_table_artifact(key="run-manifest", table=table, description=f"{out}/manifest.parquet")
    return counts


def process_scenes(scenes: list[Scene], out: str, pipeline: str, config: dict, refresh: bool = False) -> dict:
    """Submits every scene, records each outcome as it lands; returns a summary (inside a flow)."""
    version = code_version()
    storage = save_result_storage(out)
    upsert_rows(out, _pending_rows(scenes, out))
    hashes = {s.id: scene_hash(s) for s in scenes}
    futures = [process_scene.submit(s.model_dump(mode="json"), out, pipeline, config, version, storage, refresh)
               for s in scenes]
    computed: dict[str, list[str]] = {}
    cached: dict[str, list[str]] = {}
    for fut in as_completed(futures):
        row = fut.result()
        computed[row["id"]], cached[row["id"]] = row.pop("computed"), row.pop("cached")
        sc = _by_id(scenes)[row["id"]]
        upsert_rows(out, [{**row, "scene_hash": hashes[sc.id], "spec": sc.model_dump_json()}])
    ids = [s.id for s in scenes]
    counts = publish_artifacts(out, ids, f"IM-ENGINE build of {len(ids)} scenes")
    df = read_run_manifest(out)
    this = df[df["id"].isin(ids)]
    return {
        "out": out,
        "succeeded": sorted(this.loc[this["status"] == "succeeded", "id"]),
        "failed": sorted(this.loc[this["status"] == "failed", "id"]),
        "computed": computed,
        "cached": cached,
        "totals": counts,
    }


@flow(name="build-dataset", task_runner=ThreadPoolTaskRunner(max_workers=2), log_prints=True)
def build_dataset(
    manifest: str,
    out: str,
    pipeline: str = "default",
    editor: str = "simulated",
    editor_config: str | None = None,
    depth_config: str | None = None,
    ids: list[str] | None = None,
    refresh: bool = False,
    difficulty: str | None = None,
    max_edits: int = 3,
) -> dict:
    """Builds ``out`` from every scene of ``manifest`` (or the scenes ``ids``).

    Args:
        manifest: path of the scene manifest (YAML).
        out: output folder.
        pipeline: registered pipeline name.
        editor: editor backend (``simulated`` | ``gemini``).
        editor_config: editor config file (YAML), if any.
        depth_config: depth backend config file (YAML), if any.
        ids: restrict the build to these scene ids.
        refresh: recompute every stage instead of reading the cache.
        difficulty: the simulated editor's named fault rates (``clean`` | ``paper``); ``None``
            keeps the editor config's own (clean unless the file sets them).
        max_edits: editor calls per goal scene: an edit the pipeline rejects (anchor changed,
            no physically valid goal, relation not satisfied) is asked for again up to this many times.

    Returns:
        Summary: ``succeeded`` and ``failed`` ids, per-scene ``computed`` and ``cached``
        stage names, and manifest ``totals``.
    """
    m: Manifest = load_manifest(manifest)
    if ids:
        for i in ids:
            m.scene(i)  # raises ManifestError naming the unknown id
        m = m.subset(ids)
    if max_edits < 1:
        raise ImEngineError(f"max_edits must be >= 1, got {max_edits}")
    config = {"editor": editor, "editor_config": with_difficulty(load_config_file(editor_config, "editor"), difficulty),
              "depth_config": load_config_file(depth_config, "depth"), "max_edits": int(max_edits)}
    out = str(Path(out).resolve())
    atomic_write_json(Path(out) / BUILD_FILE, {
        "manifest": str(Path(manifest).resolve()), "pipeline": pipeline, "config": config,
    })
    return process_scenes(list(m.scenes), out, pipeline, config, refresh)


def run_build(manifest: str, out: str, runner: Runner = "thread", workers: int = 2, **kwargs) -> dict:
    """Runs ``build_dataset`` on the chosen task runner (the CLI's entry point), reporting to the
    server ``imengine ui`` started while it is up."""
    with settings.shared_cores(workers), report_to_ui_server() as api_url:
        flow_ = build_dataset.with_options(task_runner=make_task_runner(runner, workers))
        return {**flow_(manifest=manifest, out=out, **kwargs), "api_url": api_url}
