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
    r = runner.invoke(app, ["serve", "--cron", "0 2 * * *", "-m", str(tmp_path / "m.yaml"), "-o", str(tmp_path)])
    assert r.exit_code == 2 and "PREFECT_API_URL" in _one_error_line(r)


_FLOW_SCRIPT = """
import sys
from prefect import flow
@flow(name="imengine-server-check")
def check(x: int) -> int:
    return x + 1
assert check(41) == 42
"""


@pytest.mark.slow
def test_ui_serves_the_page_and_flows_run_against_the_server(tmp_path):
    env = {**os.environ, "PREFECT_HOME": str(tmp_path / "prefect-home")}
    env.pop("PREFECT_API_URL", None)
    ui = subprocess.Popen([sys.executable, "-m", "flows.cli", "ui"], cwd=REPO, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        line = ui.stdout.readline()  # blocks until the server is healthy and the URL is printed
        assert line.startswith("Prefect UI: http://127.0.0.1:"), line
        url = line.split(": ", 1)[1].strip()
        page = httpx.get(url + "/", timeout=30, follow_redirects=True)
        assert page.status_code == 200 and "<html" in page.text.lower()

        api = url + "/api"
        done = subprocess.run([sys.executable, "-c", _FLOW_SCRIPT], cwd=REPO, timeout=120,
                              env={**env, "PREFECT_API_URL": api}, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-2000:]
        runs = httpx.post(api + "/flow_runs/filter", json={"flows": {"name": {"any_": ["imengine-server-check"]}}},
                          timeout=30).json()
        assert len(runs) == 1 and runs[0]["state"]["type"] == "COMPLETED"
    finally:
        os.killpg(ui.pid, 15)
        ui.wait(timeout=30)
