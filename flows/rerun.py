"""``rerun_failed``: run again exactly the scenes whose status is ``failed`` in ``OUT``.

Stages a failed scene had completed come from the task cache; only the failed
stage and those after it compute. The build options are those of the last build
(``OUT/build.json``); scene entries come from that build's manifest when it still
exists (so a fixed entry is picked up), otherwise from the run manifest's ``spec``.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import settings  # Prefect environment defaults before Prefect starts

# isort: split

from prefect import flow
from prefect.task_runners import ThreadPoolTaskRunner

from imengine_core.dataset.run_manifest import failed_ids, read_run_manifest
from imengine_core.errors import ImEngineError, ManifestError
from imengine_core.manifest.scene_manifest import Scene, load_manifest

from .build import BUILD_FILE, Runner, make_task_runner, process_scenes
from .ui_server import report_to_ui_server


def failed_scenes(out: str) -> tuple[list[Scene], dict]:
    """The failed scenes of ``out`` and the build options they ran with."""
    build_file = Path(out) / BUILD_FILE
    if not build_file.exists():
        raise ImEngineError(f"{out}: no {BUILD_FILE}; is this the output folder of an 'imengine build'?")
    build = json.loads(build_file.read_text())
    ids = failed_ids(out)
    current: dict[str, Scene] = {}
    if Path(build["manifest"]).exists():
        try:
            current = {s.id: s for s in load_manifest(build["manifest"]).scenes}
        except ManifestError:
            current = {}  # the manifest is being edited and broken now: use the recorded entries
    specs = dict(read_run_manifest(out)[["id", "spec"]].itertuples(index=False))
    scenes = [current.get(i) or Scene.model_validate_json(specs[i]) for i in ids]
    return scenes, build


@flow(name="rerun-failed", task_runner=ThreadPoolTaskRunner(max_workers=2), log_prints=True)
def rerun_failed(out: str) -> dict:
    """Reruns the failed scenes of ``out``; returns the same summary as ``build_dataset``."""
    out = str(Path(out).resolve())
    scenes, build = failed_scenes(out)
    if not scenes:
        print(f"no failed scenes in {out}")
    return process_scenes(scenes, out, build["pipeline"], build["config"])


def run_rerun(out: str, runner: Runner = "thread", workers: int = 2) -> dict:
    """Runs ``rerun_failed`` on the chosen task runner (the CLI's entry point)."""
    with settings.shared_cores(workers), report_to_ui_server() as api_url:
        return {**rerun_failed.with_options(task_runner=make_task_runner(runner, workers))(out=out), "api_url": api_url}
