"""The commands: clear one-line errors, read-only queries, the UI and a flow against a real server."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from typer.testing import CliRunner

from flows.cli import app
from imengine_core.dataset.run_manifest import manifest_path, upsert_rows

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def _one_error_line(result) -> str:
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


@pytest.fixture
def out(tmp_path) -> Path:
    upsert_rows(tmp_path, [{"id": "a", "task": "goal", "status": "failed", "failed_stage": "edit", "reason": "x"},
                           {"id": "b", "task": "grasp", "status": "succeeded", "render_seconds": 1.25}])
    return tmp_path


def test_query_formats_and_filters(out):
    r = runner.invoke(app, ["query", str(out), "--where", "task == 'goal' and status == 'failed'",
                            "--columns", "id,failed_stage", "--format", "json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output) == [{"id": "a", "failed_stage": "edit"}]
    r = runner.invoke(app, ["query", str(out), "--columns", "id,status", "--format", "csv"])
    assert r.exit_code == 0 and r.output.splitlines() == ["id,status", "a,failed", "b,succeeded"]
    r = runner.invoke(app, ["query", str(out), "--columns", "id,status"])
    assert r.exit_code == 0 and "succeeded" in r.output and "2 scenes" in r.output


@pytest.mark.parametrize("where", ["status ==", "nope == 1", "__import__('os')"])
def test_bad_where_is_one_line_exit_2_and_leaves_out_intact(out, where):
    before = manifest_path(out).read_bytes()
    r = runner.invoke(app, ["query", str(out), "--where", where])
    assert r.exit_code == 2
    assert "bad --where" in _one_error_line(r)
    assert manifest_path(out).read_bytes() == before


def test_bad_manifest_is_one_line_and_nonzero(tmp_path):
    bad = tmp_path / "m.yaml"
    bad.write_text("scenes:\n  - {id: x, task: goal, target: {asset: nosuch}, anchor: {asset: mug_tree},"
                   " relation: mug_on_tree}\n")
    r = runner.invoke(app, ["build", "--manifest", str(bad), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    line = _one_error_line(r)
    assert "scene 'x'" in line and "target.asset" in line
    r = runner.invoke(app, ["build", "--manifest", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "not found" in _one_error_line(r)
    r = runner.invoke(app, ["rerun-failed", str(tmp_path / "never-built")])
    assert r.exit_code == 2 and "not found" in _one_error_line(r)


def test_serve_without_server_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    monkeypatch.setenv("PREFECT_HOME", str(tmp_path / "home"))
    r = runner.invoke(app, ["serve", "--cron", "0 2 * * *", "-m", str(tmp_path / "m.yaml"), "-o", str(tmp_path)])
    assert r.exit_code == 2 and "imengine ui" in _one_error_line(r)


def test_runs_use_the_embedded_server_without_a_live_ui_record(tmp_path, monkeypatch):
    """No record, or a record of a server that no longer answers (removed): the embedded server."""
    from flows.commands.build import free_port
    from flows.ui_server import UIServer, _write_record, record_path, report_to_ui_server

    env = {"PREFECT_HOME": str(tmp_path / "home")}
    with report_to_ui_server(env) as api:
        assert api is None and "PREFECT_API_URL" not in env
    port = free_port()
    _write_record(UIServer(url=f"http://127.0.0.1:{port}", api_url=f"http://127.0.0.1:{port}/api", pid=1), env)
    with report_to_ui_server(env) as api:
        assert api is None
    assert not record_path(env).exists()
    with report_to_ui_server({**env, "PREFECT_API_URL": "http://example.invalid/api"}) as api:
        assert api == "http://example.invalid/api"  # the user's own server wins


def test_ui_stop_without_a_server_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("PREFECT_HOME", str(tmp_path / "home"))
    r = runner.invoke(app, ["ui", "--stop"])
    assert r.exit_code == 0 and "no Prefect UI" in r.output


_FLOW_SCRIPT = """
import sys
from prefect import flow
@flow(name="imengine-server-check")
def check(x: int) -> int:
    return x + 1
assert check(41) == 42
"""


def start_ui(env: dict, *args: str) -> tuple[str, str]:
    """Runs ``imengine ui`` (it returns once the server answers); the UI's URL and the API URL it serves."""
    done = subprocess.run([sys.executable, "-m", "flows.cli", "ui", *args], cwd=REPO, env=env, timeout=180,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr[-2000:]
    line = done.stdout.splitlines()[0]
    assert line.startswith("Prefect UI: http://127.0.0.1:"), done.stdout
    url = line.split(": ", 1)[1].strip()
    return url, httpx.get(url + "/ui-settings", timeout=30).json()["api_url"]


def stop_ui(env: dict) -> None:
    subprocess.run([sys.executable, "-m", "flows.cli", "ui", "--stop"], cwd=REPO, env=env, timeout=60, check=True)


@pytest.mark.slow
def test_ui_serves_its_own_address_and_flows_run_against_it(tmp_path):
    env = {**os.environ, "PREFECT_HOME": str(tmp_path / "prefect-home")}
    env.pop("PREFECT_API_URL", None)
    url, api = start_ui(env)
    try:
        assert api == url + "/api"  # the UI's pages call the server they came from
        page = httpx.get(url + "/", timeout=30, follow_redirects=True)
        assert page.status_code == 200 and "<html" in page.text.lower()
        again = subprocess.run([sys.executable, "-m", "flows.cli", "ui"], cwd=REPO, env=env, timeout=60,
                               capture_output=True, text=True)
        assert again.returncode == 0 and url in again.stdout and "already running" in again.stdout

        done = subprocess.run([sys.executable, "-c", _FLOW_SCRIPT], cwd=REPO, timeout=120,
                              env={**env, "PREFECT_API_URL": api}, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-2000:]
        runs = httpx.post(api + "/flow_runs/filter", json={"flows": {"name": {"any_": ["imengine-server-check"]}}},
                          timeout=30).json()
        assert len(runs) == 1 and runs[0]["state"]["type"] == "COMPLETED"
    finally:
        stop_ui(env)
    with pytest.raises(httpx.HTTPError):
        httpx.get(api + "/health", timeout=5)
    assert not (tmp_path / "prefect-home" / "imengine-ui.json").exists()


@pytest.mark.parametrize("args", [
    ["build", "--manifest", "assets/manifests/demo.yaml", "--out", "OUT", "--difficulty", "hard"],
    ["bench", "goal", "--scenes", "mug-0", "--difficulty", "clean,hard"],
    ["bench", "perception", "--scenes", "mug-0", "--difficulty", "hard"],
])
def test_unknown_difficulty_is_one_line_exit_2(tmp_path, args):
    r = runner.invoke(app, [a.replace("OUT", str(tmp_path / "o")) for a in args])
    assert r.exit_code == 2 and "--difficulty: unknown 'hard'" in r.output
    assert not (tmp_path / "o").exists()


def test_bench_commands_share_the_scene_selection_and_its_errors():
    r = CliRunner().invoke(app, ["bench", "arm-hand", "--split", "dev"])
    assert r.exit_code == 2 and "--split: unknown 'dev'" in r.output
    r = CliRunner().invoke(app, ["bench", "grasp", "--scenes", "mug-0",
                                 "--manifest", "assets/manifests/goal_benchmark.yaml"])
    assert r.exit_code == 2 and "not grasp scenes: ['mug-0']" in r.output
    r = CliRunner().invoke(app, ["bench", "validation", "--manifest", "assets/manifests/grasp_benchmark.yaml"])
    assert r.exit_code == 2 and "no goal scenes selected" in r.output


def test_grasp_run_refuses_a_goal_scene_and_names_the_command_to_use(tmp_path):
    r = CliRunner().invoke(app, ["grasp", "run", "--manifest", "assets/manifests/goal_benchmark.yaml",
                                 "--scene", "mug-0", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "imengine goal run" in r.output
