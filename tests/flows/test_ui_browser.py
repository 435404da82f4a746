"""The Prefect UI as a user sees it: headless Chromium on the server ``imengine ui`` started.

A two-scene build (one scene made to fail) reports to that server without any setting
of the user's; the runs page then lists its flow run, the flow run's task runs show the
failed stage marked failed, and the scene's artifact shows its pictures. Screenshots are
kept in the test's temporary folder.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.flows.conftest import goal_scene, write_manifest
from tests.flows.test_cli import REPO, start_ui, stop_ui

pytestmark = pytest.mark.slow


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    assert path, "Debian's chromium is not installed (scripts/system_deps.sh installs it)"
    return path


def _dismiss_promotion(page) -> None:
    skip = page.get_by_role("button", name="Skip")
    if skip.count():
        skip.first.click()


def test_build_runs_and_scene_pictures_show_in_the_ui(tmp_path):
    from playwright.sync_api import sync_playwright

    env = {**os.environ, "PREFECT_HOME": str(tmp_path / "prefect-home"), "PYTHONPATH": str(REPO)}
    env.pop("PREFECT_API_URL", None)
    from flows.commands.build import free_port

    port = free_port()
    url, api = start_ui(env, "--port", str(port))
    try:
        assert url == f"http://127.0.0.1:{port}" and api == url + "/api"
        out = tmp_path / "out"
        out.mkdir()
        (out / "poison-mug-1").touch()
        manifest = write_manifest(tmp_path / "m.yaml", [goal_scene(0), goal_scene(1, seed=1)])
        build = subprocess.run(
            [sys.executable, "-m", "flows.cli", "build", "--manifest", str(manifest), "--out", str(out),
             "--pipeline", "tests.flows.toy_pipeline"],
            cwd=REPO, env=env, timeout=300, capture_output=True, text=True)
        assert build.returncode == 1, build.stderr[-3000:]  # one scene failed
        assert f"runs in the Prefect UI at {url}" in build.stderr

        runs = httpx.post(api + "/flow_runs/filter", json={"flows": {"name": {"any_": ["build-dataset"]}}},
                          timeout=30).json()
        assert len(runs) == 1, "the build did not report to the UI's server"
        run = runs[0]
        tasks = httpx.post(api + "/task_runs/filter", timeout=30,
                           json={"flow_runs": {"id": {"any_": [run["id"]]}}}).json()
        failed = [t["name"] for t in tasks if t["state"]["type"] == "FAILED"]
        assert failed and all(n.startswith("toy_edit") for n in failed)
        arts = httpx.post(api + "/artifacts/filter", timeout=30,
                          json={"artifacts": {"key": {"any_": ["scene-mug-0", "scene-mug-1"]}}}).json()
        assert {a["key"] for a in arts} == {"scene-mug-0", "scene-mug-1"}
        art = next(a for a in arts if a["key"] == "scene-mug-0")

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=_chromium(), args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 900})

            page.goto(url + "/runs", wait_until="networkidle")
            _dismiss_promotion(page)
            page.get_by_text(run["name"]).first.wait_for(timeout=30_000)
            assert "build-dataset" in page.inner_text("body")
            page.screenshot(path=str(tmp_path / "runs.png"), full_page=True)

            page.goto(url + f"/runs/flow-run/{run['id']}", wait_until="networkidle")
            _dismiss_promotion(page)
            page.get_by_text("Task Runs", exact=True).first.click()
            page.locator(".task-run-list-item").first.wait_for(timeout=30_000)
            rows = page.locator(".task-run-list-item").all_inner_texts()
            marked_failed = page.locator(".task-run-list-item .state-list-item--failed").all_inner_texts()
            assert len(rows) == len(tasks)  # every task run of the build is listed
            assert len(marked_failed) == 1 and marked_failed[0].startswith("toy_edit") and "Failed" in marked_failed[0]
            assert "1 Failed" in page.inner_text("body")
            page.screenshot(path=str(tmp_path / "task_runs.png"), full_page=True)

            page.goto(url + f"/artifacts/artifact/{art['id']}", wait_until="networkidle")
            _dismiss_promotion(page)
            page.locator("img[alt='edited']").wait_for(timeout=30_000)
            sizes = page.eval_on_selector_all("img[src^='data:image']", "els => els.map(e => e.naturalWidth)")
            assert len(sizes) == 2 and min(sizes) == 240  # original and edited, decoded
            assert "mug-0: succeeded" in page.inner_text("body")
            page.screenshot(path=str(tmp_path / "artifact.png"), full_page=True)
            browser.close()
        print("screenshots in", tmp_path)
    finally:
        stop_ui(env)
    assert not Path(env["PREFECT_HOME"], "imengine-ui.json").exists()
