"""Prefect settings for IM-ENGINE runs, applied through the environment before the first flow.

Prefect's embedded API (no ``PREFECT_API_URL``) starts a temporary server in a
subprocess that inherits this process's environment, so these defaults reach it
too. Every one is a default: a value the user exported wins.

Why each is here:

- ``PREFECT_SERVER_ANALYTICS_ENABLED=false``: no telemetry attempts from a machine
  without network (each one waits for a timeout).
- The SQLite stall. On the embedded server's SQLite database the API handler of
  ``POST /flow_runs/`` reads, then writes, in a deferred transaction. When a
  background service (the task-run recorder, turning the previous flow's task
  events into rows; the event persister) commits in between, SQLite refuses the
  upgrade at once with ``SQLITE_BUSY_SNAPSHOT`` (``busy_timeout`` does not apply to
  it), the server answers 503, and Prefect's client backs off ``2**n`` seconds
  (2 s, then 4 s, 8 s): the 2–6 s stall at the start of many flows (longer on a
  loaded machine). The competing writers are the event persister and the task-run
  recorder. The event persister is not needed to run flows or to see flow and task
  runs in the UI (only the event feed), so it is off on the embedded server; this
  makes the stalls rarer but does not remove them. Turning the task-run recorder off
  too (``PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_ENABLED=false``) removes most of
  the rest, at the price of task runs missing from the UI, so it is left to the user.
  A real server (``imengine ui``, or any ``PREFECT_API_URL``) keeps Prefect's
  defaults; on Postgres the conflict does not arise.
- ``PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS=90``: the first flow of a
  process migrates a fresh database; on a loaded 2-core machine that can pass the
  default 20 s.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Iterator

EMBEDDED_SERVER_DEFAULTS = {
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "90",
    "PREFECT_SERVER_SERVICES_EVENT_PERSISTER_ENABLED": "false",
    "PREFECT_SERVER_LOG_RETRYABLE_ERRORS": "false",
}
ANY_SERVER_DEFAULTS = {
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
}


def configure_prefect_env(environ: dict | None = None) -> dict[str, str]:
    """Sets the defaults above in ``environ`` (``os.environ``) where unset; returns what it set."""
    env = os.environ if environ is None else environ
    defaults = ANY_SERVER_DEFAULTS if env.get("PREFECT_API_URL") else EMBEDDED_SERVER_DEFAULTS
    applied = {k: v for k, v in defaults.items() if k not in env}
    env.update(applied)
    return applied


configure_prefect_env()


@contextmanager
def shared_cores(workers: int, environ: dict | None = None) -> Iterator[str | None]:
    """Within the block, each of ``workers`` scenes processed at once perceives on its share of the cores.

    Goal perception spreads one scene's pose search over ``IMENGINE_PERCEPTION_PROCESSES``
    processes (``imengine_core.perception.search_pool``; default: all available cores). With
    several scenes at once their helpers would only take turns on the same cores, so the block
    runs with it set to ``cores // workers`` (at least 1), unless the user exported it; it is
    restored after. Yields what it set (``None``: the user's value stands).
    """
    from imengine_core.perception.search_pool import ENV_PROCESSES, available_cores

    env = os.environ if environ is None else environ
    if ENV_PROCESSES in env:
        yield None
        return
    env[ENV_PROCESSES] = value = str(max(1, available_cores() // max(int(workers), 1)))
    try:
        yield value
    finally:
        env.pop(ENV_PROCESSES, None)
