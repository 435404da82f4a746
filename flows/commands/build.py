"""Commands of the daily loop: ``build``, ``rerun-failed``, ``query``, ``ui``, ``serve``."""

from __future__ import annotations

import os
import socket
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
from imengine_core.manifest.scene_manifest import load_manifest

from .common import check_difficulty, die, user_errors

console = Console(stderr=True)


# Prefect's INFO lines (each task run's start and end) go to the UI and the run's logs, not
# around the progress bar; its warnings and errors still print. A value the user exported wins.
QUIET_CONSOLE = {"PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL": "WARNING"}


def _quiet_console() -> None:
    """Applies ``QUIET_CONSOLE`` before Prefect configures its logging (on its import)."""
    for k, v in QUIET_CONSOLE.items():
        os.environ.setdefault(k, v)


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
    api_url = result.get("api_url")
    console.print(f"runs in the Prefect UI at {api_url.removesuffix('/api')}" if api_url else
                  "runs went to a temporary Prefect server; start 'imengine ui' first to see them in the UI")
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
    difficulty: Optional[str] = typer.Option(None, help="simulated editor's fault rates: clean (default) | paper "
                                                        "(about 1 edit in 10 faulty); a config file's faults win"),
    max_edits: int = typer.Option(3, "--max-edits", min=1, help="editor calls per goal scene: a rejected edit "
                                                               "(anchor changed, no valid goal, relation fails) "
                                                               "is asked for again"),
    refresh: bool = typer.Option(False, "--refresh", help="recompute every stage (ignore the cache)"),
    pipeline: str = typer.Option("default", hidden=True),
) -> None:
    """Build OUT from every scene of a manifest; failed scenes are recorded, the build goes on."""
    _quiet_console()
    from flows.build import run_build

    with user_errors():
        if runner not in ("thread", "dask"):
            die(f"unknown --runner '{runner}'; choose thread or dask")
        if editor not in ("simulated", "gemini"):
            die(f"unknown --editor '{editor}'; choose simulated or gemini")
        check_difficulty(difficulty)
        for opt, p in (("--editor-config", editor_config), ("--depth-config", depth_config)):
            if p is not None and not p.exists():
                die(f"{opt}: file not found: {p}")
        m = load_manifest(manifest)  # one clear error line for a bad manifest, before Prefect starts
        result = _with_progress(
            len(m.scenes), [s.id for s in m.scenes], str(out), run_build, str(manifest), str(out),
            runner=runner, workers=workers, editor=editor, pipeline=pipeline, refresh=refresh,
            difficulty=difficulty, max_edits=max_edits,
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
    _quiet_console()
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


def ui(
    port: int = typer.Option(0, help="port (0: a free one)"),
    host: str = typer.Option("127.0.0.1", help="bind address (loopback by default)"),
    stop: bool = typer.Option(False, "--stop", help="stop the server an earlier 'imengine ui' started"),
    foreground: bool = typer.Option(False, "--foreground", help="serve in this terminal until Ctrl-C"),
) -> None:
    """Start the Prefect server and UI in the background and print its URL; builds report to it while it is up."""
    from flows import ui_server

    if stop:
        rec = ui_server.stop_server()
        print(f"stopped the Prefect UI at {rec.url}" if rec else "no Prefect UI was recorded as running", flush=True)
        return
    rec = ui_server.running_server()
    if rec is not None:
        print(f"Prefect UI: {rec.url}", flush=True)
        print("(already running; stop it with: imengine ui --stop)", flush=True)
        return
    port = port or free_port(host)
    try:
        proc, rec = ui_server.start_server(host, port)
    except RuntimeError as e:
        die(str(e))
    print(f"Prefect UI: {rec.url}", flush=True)
    print(f"build, rerun-failed and serve report to it while it is up (API {rec.api_url})", flush=True)
    if not foreground:
        print("stop it with: imengine ui --stop", flush=True)
        return
    try:
        proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        ui_server.stop_server()


def serve(
    cron: str = typer.Option(..., help="cron schedule, e.g. \"0 2 * * *\""),
    manifest: Path = typer.Option(..., "--manifest", "-m"),
    out: Path = typer.Option(..., "--out", "-o"),
    workers: int = typer.Option(2, min=1),
    editor: str = typer.Option("simulated"),
    name: str = typer.Option("nightly-build", help="deployment name"),
) -> None:
    """Serve a scheduled dataset-build deployment (needs a Prefect server: 'imengine ui' or PREFECT_API_URL)."""
    from prefect.client.schemas.schedules import CronSchedule

    from flows.ui_server import running_server

    with user_errors():
        if not os.environ.get("PREFECT_API_URL") and running_server() is None:
            die("serve needs a running Prefect server: start one with 'imengine ui' (or export PREFECT_API_URL)")
        try:
            CronSchedule(cron=cron)
        except ValueError:
            die(f"--cron: not a valid cron expression: {cron!r}")
        load_manifest(manifest)
    from flows.build import build_dataset, make_task_runner
    from flows.settings import shared_cores
    from flows.ui_server import report_to_ui_server

    flow_ = build_dataset.with_options(task_runner=make_task_runner("thread", workers))
    with shared_cores(workers), report_to_ui_server():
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
