"""The Prefect server and UI that ``imengine ui`` starts, and how runs find it.

``imengine ui`` starts ``prefect server start`` in the background with the UI's API URL set
to the address it listens on (Prefect otherwise tells the UI ``PREFECT_SERVER_API_HOST`` and
``PREFECT_SERVER_API_PORT``, 127.0.0.1:4200, whatever ``--port`` it was started with), and
records the address and process in ``$PREFECT_HOME/imengine-ui.json``. While that server
answers, ``build``, ``rerun-failed`` and ``serve`` report to it (``report_to_ui_server``);
when it does not, runs fall back to Prefect's embedded server and the stale record is
removed. A ``PREFECT_API_URL`` the user exported always wins.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator

RECORD_NAME = "imengine-ui.json"
LOG_NAME = "imengine-ui.log"


@dataclass(frozen=True)
class UIServer:
    """A recorded server: its UI address, API URL and process id."""

    url: str
    api_url: str
    pid: int


def prefect_home(environ: dict | None = None) -> Path:
    """``$PREFECT_HOME`` (default ``~/.prefect``), where Prefect keeps its profiles and database."""
    env = os.environ if environ is None else environ
    return Path(env.get("PREFECT_HOME") or Path.home() / ".prefect").expanduser()


def record_path(environ: dict | None = None) -> Path:
    """Where ``imengine ui`` records the server it started."""
    return prefect_home(environ) / RECORD_NAME


def healthy(api_url: str, timeout: float = 2.0) -> bool:
    """Whether the Prefect API at ``api_url`` answers its health check."""
    import httpx

    try:
        return httpx.get(f"{api_url.rstrip('/')}/health", timeout=timeout).status_code == 200
    except httpx.HTTPError:
        return False


def read_record(environ: dict | None = None) -> UIServer | None:
    """The recorded server, or ``None`` (no record, or one that cannot be read)."""
    path = record_path(environ)
    try:
        return UIServer(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError):
        return None


def running_server(environ: dict | None = None) -> UIServer | None:
    """The recorded server when it answers; a record of a server that does not is removed."""
    rec = read_record(environ)
    if rec is None:
        return None
    if healthy(rec.api_url):
        return rec
    record_path(environ).unlink(missing_ok=True)
    return None


def server_env(host: str, port: int, environ: dict | None = None) -> dict[str, str]:
    """The environment of a server on ``host:port`` whose UI talks to that same address."""
    env = dict(os.environ if environ is None else environ)
    env.pop("PREFECT_API_URL", None)
    env.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    env.update(PREFECT_SERVER_API_HOST=host, PREFECT_SERVER_API_PORT=str(port),
               PREFECT_UI_API_URL=f"http://{host}:{port}/api")
    return env


def start_server(host: str, port: int, timeout: float = 90.0,
                 environ: dict | None = None) -> tuple[subprocess.Popen, UIServer]:
    """Starts ``prefect server start`` (API + UI) on ``host:port``, waits for its health check
    and records it.

    The server runs in a session of its own, with its output in ``$PREFECT_HOME/imengine-ui.log``,
    so that it outlives the command that started it and ``stop_server`` can end it with the
    processes it started.

    Args:
        host, port: the address to listen on.
        timeout: seconds to wait for the health check.
        environ: the environment to start it in (default ``os.environ``).
    """
    env = server_env(host, port, environ)
    home = prefect_home(env)
    home.mkdir(parents=True, exist_ok=True)
    log = open(home / LOG_NAME, "ab")
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "prefect", "server", "start", "--host", host, "--port", str(port)],
            env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )
    finally:
        log.close()
    api_url = f"http://{host}:{port}/api"
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            tail = (home / LOG_NAME).read_text(errors="replace")[-500:]
            raise RuntimeError(f"prefect server exited with code {proc.returncode}: {tail}")
        if healthy(api_url):
            rec = UIServer(url=f"http://{host}:{port}", api_url=api_url, pid=proc.pid)
            _write_record(rec, env)
            return proc, rec
        time.sleep(0.3)
    _terminate(proc.pid)
    raise RuntimeError(f"prefect server did not answer on {host}:{port} within {timeout:.0f} s "
                       f"(log: {home / LOG_NAME})")


def _write_record(rec: UIServer, environ: dict | None = None) -> None:
    from imengine_core.atomic import atomic_write_json

    atomic_write_json(record_path(environ), asdict(rec))


def _terminate(pid: int, timeout: float = 20.0) -> None:
    """SIGTERM to the server's process group (its uvicorn and services), SIGKILL after ``timeout``."""
    for sig, wait in ((signal.SIGTERM, timeout), (signal.SIGKILL, 5.0)):
        try:
            group = os.getpgid(pid)
            if group == os.getpgid(0):  # never our own group: only the server itself
                os.kill(pid, sig)
            else:
                os.killpg(group, sig)
        except ProcessLookupError:
            return
        except PermissionError:
            os.kill(pid, sig)
        deadline = time.time() + wait
        while time.time() < deadline:
            try:
                done, _ = os.waitpid(pid, os.WNOHANG)
                if done:
                    return
            except ChildProcessError:  # not our child: poll for its existence
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    return
            time.sleep(0.2)


def stop_server(environ: dict | None = None) -> UIServer | None:
    """Stops the recorded server and removes its record; returns what was stopped (``None``: nothing)."""
    rec = read_record(environ)
    record_path(environ).unlink(missing_ok=True)
    if rec is None:
        return None
    _terminate(rec.pid)
    return rec


@contextmanager
def report_to_ui_server(environ: dict | None = None) -> Iterator[str | None]:
    """Within the block, flows report to the server ``imengine ui`` started, while it answers.

    Yields the API URL runs report to: the user's ``PREFECT_API_URL``, the recorded server's,
    or ``None`` (Prefect's embedded server). Both the environment (for processes the run
    starts, such as Dask workers) and Prefect's settings context are set, and restored after.
    """
    env = os.environ if environ is None else environ
    if env.get("PREFECT_API_URL"):
        yield env["PREFECT_API_URL"]
        return
    rec = running_server(env)
    if rec is None:
        yield None
        return
    from prefect.settings import PREFECT_API_URL, temporary_settings

    env["PREFECT_API_URL"] = rec.api_url
    try:
        with temporary_settings(updates={PREFECT_API_URL: rec.api_url}):
            yield rec.api_url
    finally:
        env.pop("PREFECT_API_URL", None)
