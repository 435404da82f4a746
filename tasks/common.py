"""Settings shared by the stage tasks: caching, result storage, retries, pipelines.

A stage is a Prefect task ``stage(scene, scene_dir, upstream, **config) -> StageResult``:
it reads its inputs from and writes its outputs to the scene folder ``OUT/scenes/<id>/``
and returns the relative paths it wrote, its metrics and its compute time. Its cache
key is its inputs plus its own source (``INPUTS + TASK_SOURCE``). A change inside
``imengine_core`` does not change that key (the core is edited far more often than a
dataset is rebuilt); the run manifest records ``code_version`` per scene, and
``imengine build --refresh`` recomputes every stage.
"""

from __future__ import annotations

import hashlib
import importlib
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

from prefect import Task, task
from prefect.cache_policies import INPUTS, TASK_SOURCE
from prefect.filesystems import LocalFileSystem, RemoteFileSystem, WritableFileSystem
from prefect.tasks import exponential_backoff

import imengine_core
from imengine_core.atomic import atomic_write_bytes
from imengine_core.errors import ImEngineError

STAGE_CACHE_POLICY = INPUTS + TASK_SOURCE
RESULTS_DIR = ".prefect-results"
SCENES_DIR = "scenes"
TRANSIENT_HTTP_CODES = frozenset({408, 425, 429, 500, 502, 503, 504})


@dataclass(frozen=True)
class StageResult:
    """What a stage reports back to the flow (small; the data itself is on disk).

    Attributes:
        stage: the stage name.
        artifacts: files written, ``{name: path relative to the scene folder}``.
        metrics: scalar metrics, ``{name: value}``.
        seconds: compute time of the stage [s].
    """

    stage: str
    artifacts: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0

    def missing(self, scene_dir: str | Path) -> list[str]:
        """Artifacts that are no longer on disk (then the cached result is stale)."""
        return [p for p in self.artifacts.values() if not (Path(scene_dir) / p).exists()]


class Timer:
    """Context manager measuring wall time [s] in ``.seconds``."""

    def __enter__(self) -> "Timer":
        self._t0 = time.perf_counter()
        self.seconds = 0.0
        return self

    def __exit__(self, *exc) -> None:
        self.seconds = time.perf_counter() - self._t0


@lru_cache(maxsize=1)
def code_version() -> str:
    """``<package version>+<hash of the imengine_core and tasks sources>``, computed once per process."""
    h = hashlib.sha256()
    for pkg in (Path(imengine_core.__file__).parent, Path(__file__).parent):
        for f in sorted(pkg.rglob("*.py")):
            h.update(str(f.relative_to(pkg.parent)).encode())
            h.update(f.read_bytes())
    return f"{imengine_core.__version__}+{h.hexdigest()[:12]}"


class AtomicLocalFileSystem(LocalFileSystem):
    """Local result storage whose writes are atomic, so a killed run leaves no torn result."""

    _block_type_name = "IM-ENGINE Atomic Local File System"
    _block_type_slug = "imengine-atomic-local-file-system"

    def write_path(self, path: str, content: bytes, **_dispatch) -> str:  # type: ignore[override]
        # ``_dispatch`` takes Prefect's ``_sync`` flag of its sync/async dispatch.
        return str(atomic_write_bytes(self._resolve_path(path), content))

    async def awrite_path(self, path: str, content: bytes) -> str:  # type: ignore[override]
        return self.write_path(path, content)


def result_storage(out: str) -> WritableFileSystem:
    """Where persisted task results live: ``OUT/.prefect-results`` (a local path or an fsspec URL)."""
    if "://" in str(out) and not str(out).startswith("file://"):
        return RemoteFileSystem(basepath=f"{str(out).rstrip('/')}/{RESULTS_DIR}")
    base = Path(str(out).removeprefix("file://")).resolve() / RESULTS_DIR
    return AtomicLocalFileSystem(basepath=str(base))


def save_result_storage(out: str) -> str:
    """Saves ``result_storage(out)`` as a block (Prefect needs result storage server-side
    so any worker can load it) and returns its ``<block-type>/<name>`` reference."""
    block = result_storage(out)
    name = "results-" + hashlib.sha256(block.basepath.encode()).hexdigest()[:12]
    block.save(name=name, overwrite=True)
    return f"{block.get_block_type_slug()}/{name}"


def scene_dir(out: str | Path, scene_id: str) -> Path:
    """``OUT/scenes/<id>``."""
    return Path(out) / SCENES_DIR / scene_id


def remove_stale_temp_files(folder: str | Path) -> list[Path]:
    """Deletes temp files a killed atomic write left behind (``.<name>.*.tmp``)."""
    removed = []
    for p in Path(folder).glob(".*.tmp"):
        p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def is_transient(exc: BaseException | None) -> bool:
    """Whether an error may go away on retry: timeouts, dropped connections, HTTP 408/429/5xx.

    Library errors about the input (``ImEngineError``) are never transient, unless
    they say so with a ``transient = True`` attribute.
    """
    if exc is None:
        return False
    flag = getattr(exc, "transient", None)
    if flag is not None:
        return bool(flag)
    if isinstance(exc, ImEngineError):
        return False
    if isinstance(exc, (TimeoutError, ConnectionError)):
        return True
    code = getattr(exc, "status_code", None) or getattr(exc, "code", None)
    if code is None and getattr(exc, "response", None) is not None:
        code = getattr(exc.response, "status_code", None)
    return isinstance(code, int) and code in TRANSIENT_HTTP_CODES


def _exception_of(state) -> BaseException | None:
    try:
        state.result(raise_on_failure=True)
    except BaseException as e:  # noqa: BLE001 — we classify whatever the task raised
        return e
    return None


def retry_if_transient(task_: Task, task_run, state) -> bool:
    """Prefect ``retry_condition_fn``: retry only errors classed as transient."""
    return is_transient(_exception_of(state))


def retry_unless_input_error(task_: Task, task_run, state) -> bool:
    """Prefect ``retry_condition_fn`` for remote services (the editor): retry anything but bad input."""
    exc = _exception_of(state)
    return exc is not None and (is_transient(exc) or not isinstance(exc, ImEngineError))


def stage_task(name: str, *, remote: bool = False, retries: int | None = None) -> Callable[[Callable], Task]:
    """Decorator making a stage function a Prefect task with the shared settings.

    Args:
        name: the stage name (task name and manifest column prefix).
        remote: the stage calls a remote service (the image editor): more retries with
            exponential backoff, on any error except bad input.
        retries: override of the number of retries.
    """
    n = retries if retries is not None else (4 if remote else 2)
    return task(
        name=name,
        cache_policy=STAGE_CACHE_POLICY,
        persist_result=True,
        retries=n,
        retry_delay_seconds=exponential_backoff(backoff_factor=2 if remote else 1)(n) if n else 0,
        retry_jitter_factor=0.5 if remote else None,
        retry_condition_fn=retry_unless_input_error if remote else retry_if_transient,
    )


@dataclass(frozen=True)
class Stage:
    """A named stage of a pipeline.

    Attributes:
        name: stage name.
        task: the Prefect task.
        config_keys: the build options the stage receives (``editor``, ``editor_config``…);
            only these enter its cache key.
        reedit: a re-edit starts here: the stage takes ``attempt`` (0, 1, …), and when it or a
            later stage raises ``EditRejected``, the scene runs again from it with the next
            attempt, up to the build's ``max_edits`` editor calls.
    """

    name: str
    task: Task
    config_keys: tuple[str, ...] = ()
    reedit: bool = False


_PIPELINES: dict[str, dict[str, tuple[Stage, ...]]] = {}


def register_pipeline(name: str, goal: list[Stage], grasp: list[Stage]) -> None:
    """Registers the ordered stages of each scene task under ``name`` (re-registering replaces)."""
    _PIPELINES[name] = {"goal": tuple(goal), "grasp": tuple(grasp)}


def get_pipeline(name: str) -> dict[str, tuple[Stage, ...]]:
    """The pipeline ``name``: ``default``, ``goal-generation`` (``tasks/pipeline.py``), or one
    registered under the name of the module that registers it (so a worker process that has not
    imported it yet imports it here)."""
    if name not in _PIPELINES:
        from . import pipeline  # noqa: F401  (registers the default pipelines)
    if name not in _PIPELINES and name.replace(".", "").replace("_", "").isalnum():
        try:
            importlib.import_module(name)
        except ImportError:
            pass
    if name not in _PIPELINES:
        raise ImEngineError(f"unknown pipeline '{name}'; known pipelines: {', '.join(sorted(_PIPELINES)) or 'none'}")
    return _PIPELINES[name]


def stage_config(stage: Stage, config: dict[str, Any]) -> dict[str, Any]:
    """The subset of the build options that ``stage`` takes."""
    return {k: config.get(k) for k in stage.config_keys}


EVALUATION_DIR = "evaluation"


def evaluation_dir(scene_folder: str | Path) -> Path:
    """``OUT/evaluation/<id>``: the sealed ground truth of a scene's edit.

    Kept outside ``OUT/scenes/<id>`` so that nothing perception reads sits next to it.
    """
    folder = Path(scene_folder)
    return folder.parent.parent / EVALUATION_DIR / folder.name
