"""Commands of the daily loop: ``build``, ``rerun-failed``, ``query``, ``ui``, ``serve``."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Optional

import pandas as pd
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from imengine_core.dataset.run_manifest import RunManifestError, manifest_path, query_run_manifest, read_run_manifest
from imengine_core.dataset.scene_manifest import load_manifest

from .common import die, user_errors

console = Console(stderr=True)


def _with_progress(total: int, ids: list[str] | None, out: str, fn, *args, **kwargs) -> dict:
    """Runs ``fn`` in a thread; a progress bar counts finished scenes in ``OUT/manifest.parquet``."""
    result: dict = {}
    errors: list[BaseException] = []

    def target():
        try:
            result.update(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 — re-raised in the caller's thread
            errors.append(e)

    th = threading.Thread(target=target, daemon=True)
    start = time.time()
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[failed]} failed"), TimeElapsedColumn(), console=console) as bar:
        job = bar.add_task("scenes", total=total, failed=0)
        th.start()
        while th.is_alive():
            th.join(0.5)
            try:
                df = read_run_manifest(out)
            except RunManifestError:
                continue
            fresh = df[(df["updated_at"] >= time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(start)))
                       & df["status"].isin(["succeeded", "failed"])]
            if ids is not None:
                fresh = fresh[fresh["id"].isin(ids)]
            bar.update(job, completed=len(fresh), failed=int((fresh["status"] == "failed").sum()))
        bar.update(job, completed=total)
    if errors:
        raise errors[0]
    return result


def _summary(result: dict, out: str) -> None:
    df = read_run_manifest(out)
    failed = df[df["id"].isin(result.get("failed", []))]
    n_comp = sum(len(v) for v in result.get("computed", {}).values())
    n_cache = sum(len(v) for v in result.get("cached", {}).values())
    console.print(f"{len(result.get('succeeded', []))} succeeded, {len(result.get('failed', []))} failed; "
                  f"{n_comp} stages computed, {n_cache} from cache -> {manifest_path(out)}")
    if len(failed):
        t = Table("id", "stage", "reason", title="failed scenes")
        for r in failed.itertuples():
            t.add_row(str(r.id), str(r.failed_stage), str(r.reason))
        console.print(t)


def build(
    manifest: Path = typer.Option(..., "--manifest", "-m", help="scene manifest (YAML)"),
    out: Path = typer.Option(..., "--out", "-o", help="output folder"),
    runner: str = typer.Option("thread", help="task runner: thread | dask"),
    workers: int = typer.Option(2, min=1, help="scenes processed at once"),
    editor: str = typer.Option("simulated", help="editor backend: simulated | gemini"),
    editor_config: Optional[Path] = typer.Option(None, help="editor config (YAML)"),
    depth_config: Optional[Path] = typer.Option(None, help="depth backend config (YAML)"),
    refresh: bool = typer.Option(False, "--refresh", help="recompute every stage (ignore the cache)"),
    pipeline: str = typer.Option("default", hidden=True),
) -> None:
    """Build OUT from every scene of a manifest; failed scenes are recorded, the build goes on."""
    from flows.build import run_build

    with user_errors():
        if runner not in ("thread", "dask"):
            die(f"unknown --runner '{runner}'; choose thread or dask")
        if editor not in ("simulated", "gemini"):
            die(f"unknown --editor '{editor}'; choose simulated or gemini")
        for opt, p in (("--editor-config", editor_config), ("--depth-config", depth_config)):
            if p is not None and not p.exists():
                die(f"{opt}: file not found: {p}")
        m = load_manifest(manifest)  # one clear error line for a bad manifest, before Prefect starts
        result = _with_progress(
            len(m.scenes), [s.id for s in m.scenes], str(out), run_build, str(manifest), str(out),
            runner=runner, workers=workers, editor=editor, pipeline=pipeline, refresh=refresh,
            editor_config=str(editor_config) if editor_config else None,
            depth_config=str(depth_config) if depth_config else None,
        )
    _summary(result, str(out))
    raise typer.Exit(1 if result.get("failed") else 0)


def rerun_failed(
    out: Path = typer.Argument(..., help="output folder of an earlier build"),
    runner: str = typer.Option("thread", help="task runner: thread | dask"),
    workers: int = typer.Option(2, min=1),
) -> None:
    """Rerun exactly the failed scenes of OUT (their completed stages come from the cache)."""
    from flows.rerun import run_rerun
    from imengine_core.dataset.run_manifest import failed_ids

    with user_errors():
        if not manifest_path(out).exists():
            die(f"{manifest_path(out)}: not found; is {out} the output folder of a build?")
        ids = failed_ids(out)
        result = _with_progress(len(ids), ids, str(out), run_rerun, str(out), runner=runner, workers=workers)
    _summary(result, str(out))
    raise typer.Exit(1 if result.get("failed") else 0)


def query(
    out: Path = typer.Argument(..., help="output folder"),
    where: Optional[str] = typer.Option(None, "--where", "-w", help="pandas query, e.g. \"status == 'failed'\""),
    columns: Optional[str] = typer.Option(None, "--columns", "-c", help="comma-separated columns"),
    fmt: str = typer.Option("table", "--format", "-f", help="table | json | csv"),
) -> None:
    """Query OUT/manifest.parquet (read-only)."""
    with user_errors():
        if fmt not in ("table", "json", "csv"):
            die(f"unknown --format '{fmt}'; choose table, json or csv")
        if not manifest_path(out).exists():
            die(f"{manifest_path(out)}: not found")
        cols = [c.strip() for c in columns.split(",") if c.strip()] if columns else None
        df = query_run_manifest(read_run_manifest(out), where, cols)
    if fmt == "json":
        sys.stdout.write(df.to_json(orient="records", indent=2) + "\n")
    elif fmt == "csv":
        sys.stdout.write(df.to_csv(index=False))
    else:
        show = df if cols else df[[c for c in df.columns if c not in ("spec", "artifacts", "scene_dir")]]
        t = Table(*map(str, show.columns), title=f"{len(show)} scenes")
        for rec in show.itertuples(index=False):
            t.add_row(*["" if pd.isna(v) else (f"{v:.4g}" if isinstance(v, float) else str(v)) for v in rec])
        Console().print(t)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def start_server(host: str, port: int, timeout: float = 90.0) -> subprocess.Popen:
    """Starts ``prefect server start`` (API + UI) and waits until its health check answers."""
    import httpx

    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": os.environ.get("PREFECT_SERVER_ANALYTICS_ENABLED", "false")}
    env.pop("PREFECT_API_URL", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "prefect", "server", "start", "--host", host, "--port", str(port)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"prefect server exited with code {proc.returncode}: {proc.stderr.read().decode()[-500:]}")
        try:
            if httpx.get(f"http://{host}:{port}/api/health", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    proc.terminate()
    raise RuntimeError(f"prefect server did not answer on {host}:{port} within {timeout:.0f} s")


def ui(
    port: int = typer.Option(0, help="port (0: a free one)"),
    host: str = typer.Option("127.0.0.1", help="bind address (loopback by default)"),
) -> None:
    """Start the Prefect server and UI, print the URL, serve until Ctrl-C."""
    port = port or free_port(host)
    try:
        proc = start_server(host, port)
    except RuntimeError as e:
        die(str(e))
    print(f"Prefect UI: http://{host}:{port}", flush=True)
    print(f"point runs at it with: export PREFECT_API_URL=http://{host}:{port}/api", flush=True)
    try:
        proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
        proc.wait(timeout=20)


def serve(
    cron: str = typer.Option(..., help="cron schedule, e.g. \"0 2 * * *\""),
    manifest: Path = typer.Option(..., "--manifest", "-m"),
    out: Path = typer.Option(..., "--out", "-o"),
    workers: int = typer.Option(2, min=1),
    editor: str = typer.Option("simulated"),
    name: str = typer.Option("nightly-build", help="deployment name"),
) -> None:
    """Serve a scheduled dataset-build deployment (needs a Prefect server: PREFECT_API_URL)."""
    from prefect.client.schemas.schedules import CronSchedule

    with user_errors():
        if not os.environ.get("PREFECT_API_URL"):
            die("serve needs a running Prefect server: start one with 'imengine ui' and export PREFECT_API_URL")
        try:
            CronSchedule(cron=cron)
        except ValueError:
            die(f"--cron: not a valid cron expression: {cron!r}")
        load_manifest(manifest)
    from flows.build import build_dataset, make_task_runner
    from flows.settings import shared_cores

    flow_ = build_dataset.with_options(task_runner=make_task_runner("thread", workers))
    with shared_cores(workers):
        flow_.serve(
            name=name, cron=cron,
            parameters={"manifest": str(manifest.resolve()), "out": str(out.resolve()), "editor": editor},
        )


def register(app: typer.Typer) -> None:
    app.command("build")(build)
    app.command("rerun-failed")(rerun_failed)
    app.command("query")(query)
    app.command("ui")(ui)
    app.command("serve")(serve)
