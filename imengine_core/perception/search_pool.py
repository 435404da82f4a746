"""One scene's pose search shared between this process and helper processes.

The pose searches do many things that do not depend on each other: the templates SIFT
matches against, the ICP starts of the geometric search, the turns of a render-and-compare
candidate, the basins it refines, the poses of one sweep of a coordinate search. A
``SceneMap`` runs such a list of items on this process and on the pool's helpers, each item
where a process is free (a shared counter hands them out), and returns the results in item
order. Every process holds its own copy of the scene (``SearchInputs.open``: its own GL
context and renderer), and an item's result depends on the item and the scene alone (the
renderers' caches hold what rendering again would give; the software rasteriser is
deterministic), so the pose does not depend on how many processes searched for it.

Threads cannot share this work: ``mjr_render`` holds the GIL. Helpers are started with
``spawn`` (neither Open3D's OpenMP runtime nor an EGL context is safe across a fork), which costs
an interpreter and its imports, about 1.4 s of one core; ``start_helpers`` starts them early
(perception starts them before segmentation) and they serve every later scene of the process.

``IMENGINE_PERCEPTION_PROCESSES`` sets the number of processes per scene (default: the
available cores, at most ``MAX_PROCESSES``); runners that perceive several scenes at once
set it to their share of the cores (1: no helpers).
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import queue
import sys
import threading
import traceback
import types
import warnings
from contextlib import contextmanager
from typing import Any, Callable, Generic, Iterator, Protocol, TypeVar

from ..errors import ImEngineError

ENV_PROCESSES = "IMENGINE_PERCEPTION_PROCESSES"
MAX_PROCESSES = 4


class SearchState(Protocol):
    """What a process builds from the scene's inputs to run search items on."""

    def close(self) -> None: ...


S = TypeVar("S", bound=SearchState)
S_co = TypeVar("S_co", bound=SearchState, covariant=True)


class SearchInputs(Protocol[S_co]):
    """A scene's search inputs: picklable, opened once in every process that searches."""

    def open(self) -> S_co: ...


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def default_processes() -> int:
    """Processes per scene: ``IMENGINE_PERCEPTION_PROCESSES``, else the available cores (at most ``MAX_PROCESSES``)."""
    v = os.environ.get(ENV_PROCESSES, "").strip()
    if v:
        try:
            n = int(v)
        except ValueError:
            n = 0
        if n < 1:
            raise ImEngineError(f"{ENV_PROCESSES} must be a whole number >= 1, got '{v}'")
        return n
    return max(1, min(available_cores(), MAX_PROCESSES))


def _helper_main(inbox, results, lock, job, nxt) -> None:
    """A helper's loop: opens each scene it is sent and works on the items of each map it is sent."""
    # One OpenMP thread (Open3D's ICP): the processes already share the cores; Open3D's results
    # do not depend on its thread count (checked on the goal benchmark's ICP stages).
    os.environ["OMP_NUM_THREADS"] = "1"
    from ..blas import blas_threads

    state, key = None, None
    parent = os.getppid()
    with blas_threads(1):
        while True:
            try:
                msg = inbox.get(timeout=2.0)
            except queue.Empty:
                if os.getppid() != parent:
                    break  # the parent is gone (killed: it could not stop this helper)
                continue
            if msg is None:
                break
            if msg[0] == "scene":
                if state is not None:
                    state.close()
                state, key = None, msg[1]
                if msg[2] is not None:
                    try:
                        state = msg[2].open()
                    except Exception:  # noqa: BLE001 — the helper then takes no items of this scene
                        traceback.print_exc()
                        state = None
                continue
            _, j, k, fn, items = msg
            if state is None or k != key:
                continue
            while True:
                with lock:
                    if job.value != j or nxt.value >= len(items):
                        break
                    i = nxt.value
                    nxt.value = i + 1
                try:
                    results.put((j, i, True, fn(state, items[i])))
                except Exception:  # noqa: BLE001 — this process computes the item again and raises
                    results.put((j, i, False, traceback.format_exc()))
    if state is not None:
        state.close()


@contextmanager
def _main_hidden() -> Iterator[None]:
    """Starts a helper without the caller's main module: ``spawn`` would import it in the helper
    again, running a script's top level (one without a ``__main__`` guard would perceive its scenes
    there too). The helper runs library code only; its arguments pickle by this module's names."""
    main = sys.modules["__main__"]
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


class _HelperDied(Exception):
    pass


class SearchPool:
    """Helper processes (``processes - 1``) that take items of a ``SceneMap``'s maps."""

    def __init__(self, processes: int):
        ctx = mp.get_context("spawn")
        self._lock = ctx.Lock()
        self._job = ctx.RawValue("q", 0)
        self._next = ctx.RawValue("q", 0)
        self._results = ctx.Queue()
        self._helpers = []
        try:
            for _ in range(max(processes - 1, 0)):
                inbox = ctx.Queue()
                p = ctx.Process(target=_helper_main, args=(inbox, self._results, self._lock, self._job, self._next),
                                name="imengine-search", daemon=True)
                with _main_hidden():
                    p.start()
                self._helpers.append((p, inbox))
        except BaseException:
            self.close()
            raise
        self.processes = 1 + len(self._helpers)
        self._jobs = itertools.count(1)
        self._keys = itertools.count(1)
        self._key: int | None = None
        self.busy = threading.Lock()  # one scene at a time; a second thread searches alone

    @property
    def alive(self) -> bool:
        return bool(self._helpers) and all(p.is_alive() for p, _ in self._helpers)

    def bind(self, inputs: SearchInputs[SearchState] | None) -> None:
        """Sends the scene to the helpers (they open it at once, in the background); ``None`` closes it there."""
        self._key = next(self._keys) if inputs is not None else None
        for _, inbox in self._helpers:
            inbox.put(("scene", self._key, inputs))

    def map(self, fn: Callable[[Any, Any], Any], items: list, state: SearchState) -> list:
        """``[fn(state, x) for x in items]``, shared with the helpers; ``fn`` must be a module-level function."""
        n = len(items)
        if n < 2 or not self.alive:
            return [fn(state, x) for x in items]
        j = next(self._jobs)
        with self._lock:
            self._job.value, self._next.value = j, 0
        for _, inbox in self._helpers:
            inbox.put(("map", j, self._key, fn, items))
        out: list = [None] * n
        done = [False] * n
        try:
            while True:
                with self._lock:
                    i = self._next.value
                    if i >= n:
                        break
                    self._next.value = i + 1
                out[i], done[i] = fn(state, items[i]), True
            pending = n - sum(done)  # taken by the helpers
            while pending:
                try:
                    jj, i, ok, value = self._results.get(timeout=0.5)
                except queue.Empty:
                    if not self.alive:
                        raise _HelperDied from None
                    continue
                if jj != j:
                    continue  # a late answer of an earlier map
                out[i] = value if ok else fn(state, items[i])  # an error is raised here, with its own traceback
                done[i], pending = True, pending - 1
        except _HelperDied:
            # What the helpers had taken is computed here; later maps run here alone.
            self.close()
            return [out[i] if done[i] else fn(state, items[i]) for i in range(n)]
        finally:
            with self._lock:
                self._job.value = 0  # helpers stop taking this map's items
        return out

    def close(self) -> None:
        for _p, inbox in self._helpers:
            try:
                inbox.put(None)
            except Exception:  # noqa: BLE001 — a dead helper or closed queue: nothing left to stop
                pass
        for p, _ in self._helpers:
            p.join(timeout=2.0)
            if p.is_alive():
                p.terminate()
        self._helpers = []


_POOL: SearchPool | None = None
_POOL_LOCK = threading.Lock()


def start_helpers(processes: int | None = None) -> SearchPool | None:
    """The process's pool with ``processes`` (default ``default_processes()``) in all, started if it is not;
    ``None`` for one process, or where this process may not start any (a daemon process)."""
    global _POOL
    n = default_processes() if processes is None else int(processes)
    if n < 2 or mp.current_process().daemon:
        return None
    with _POOL_LOCK:
        if _POOL is None or _POOL.processes != n or not _POOL.alive:
            if _POOL is not None:
                _POOL.close()
                _POOL = None
            try:
                _POOL = SearchPool(n)
            except Exception as e:  # noqa: BLE001 — the search runs in this process alone
                warnings.warn(f"perception: no helper processes ({type(e).__name__}: {e}); searching in one process",
                              RuntimeWarning, stacklevel=2)
                return None
        return _POOL


class SceneMap(Generic[S]):
    """``map(fn, items)`` over one opened scene: on this process alone, or shared with a pool's helpers."""

    def __init__(self, state: S, pool: SearchPool | None = None):
        self.state = state
        self.pool = pool

    @property
    def processes(self) -> int:
        """Processes that take items now (1: this one alone)."""
        return self.pool.processes if self.pool is not None and self.pool.alive else 1

    def map(self, fn: Callable[[Any, Any], Any], items) -> list:
        items = list(items)
        if self.pool is None:
            return [fn(self.state, x) for x in items]
        return self.pool.map(fn, items, self.state)


@contextmanager
def scene_map(inputs: SearchInputs[S], processes: int | None = None) -> Iterator[SceneMap[S]]:
    """Opens ``inputs`` here (and in the pool's helpers, for ``processes`` > 1) for the block's maps."""
    state = inputs.open()
    pool = start_helpers(processes)
    if pool is not None and not pool.busy.acquire(blocking=False):
        pool = None  # another thread's scene has the helpers
    try:
        if pool is not None:
            pool.bind(inputs)
        yield SceneMap(state, pool)
    finally:
        if pool is not None:
            pool.bind(None)
            pool.busy.release()
        state.close()
