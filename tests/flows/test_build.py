"""``build_dataset`` and ``rerun_failed`` on real Prefect (embedded API), with the toy pipeline."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flows.build import run_build
from flows.rerun import run_rerun
from imengine_core.dataset.run_manifest import read_run_manifest
from tests.flows.conftest import goal_scene, grasp_scene, write_manifest
from tests.flows.toy_pipeline import PIPELINE

REPO = Path(__file__).resolve().parents[2]


def _rows(out) -> dict[str, dict]:
    df = read_run_manifest(out)
    assert df["id"].is_unique
    return {r["id"]: r for r in df.to_dict("records")}


def test_failure_is_recorded_and_rerun_processes_only_that_scene(small_manifest, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "poison-mug-1").touch()
    s = run_build(str(small_manifest), str(out), pipeline=PIPELINE)
    rows = _rows(out)
    assert s["failed"] == ["mug-1"] and len(s["succeeded"]) == 3
    assert rows["mug-1"]["status"] == "failed" and rows["mug-1"]["failed_stage"] == "toy_edit"
    assert "editor refused scene mug-1" in rows["mug-1"]["reason"]
    assert all(rows[i]["status"] == "succeeded" and rows[i]["failed_stage"] == "" for i in s["succeeded"])
    assert rows["cup-0"]["toy_edit_score"] == 0.5 and rows["cup-0"]["toy_render_seconds"] > 0

    (out / "poison-mug-1").unlink()  # the cause is removed
    r = run_rerun(str(out))
    assert r["succeeded"] == ["mug-1"] and r["failed"] == []
    assert r["computed"] == {"mug-1": ["toy_edit"]} and r["cached"] == {"mug-1": ["toy_render"]}
    rows = _rows(out)
    assert len(rows) == 4 and all(v["status"] == "succeeded" for v in rows.values())
    assert (out / "scenes" / "mug-1" / "edited.txt").read_text().endswith("edited by simulated\n")


def test_identical_build_is_all_cache_and_a_changed_scene_recomputes_alone(tmp_path):
    scenes = [goal_scene(0), goal_scene(1), grasp_scene(0)]
    m = write_manifest(tmp_path / "m.yaml", scenes)
    out = tmp_path / "out"
    first = run_build(str(m), str(out), pipeline=PIPELINE)
    assert all(v == ["toy_render", "toy_edit"] for v in first["computed"].values())
    second = run_build(str(m), str(out), pipeline=PIPELINE)
    assert all(v == [] for v in second["computed"].values()), second["computed"]
    assert all(v == ["toy_render", "toy_edit"] for v in second["cached"].values())

    scenes[2] = grasp_scene(0, seed=7)
    write_manifest(m, scenes)
    third = run_build(str(m), str(out), pipeline=PIPELINE)
    assert third["computed"] == {"mug-0": [], "mug-1": [], "cup-0": ["toy_render", "toy_edit"]}
    assert "seed=7" in (out / "scenes" / "cup-0" / "s0.txt").read_text()
    assert _rows(out)["cup-0"]["toy_render_seed"] == 7.0

    # A cached result whose files were deleted is computed again.
    (out / "scenes" / "mug-0" / "edited.txt").unlink()
    fourth = run_build(str(m), str(out), pipeline=PIPELINE)
    assert fourth["computed"]["mug-0"] == ["toy_edit"] and (out / "scenes" / "mug-0" / "edited.txt").exists()


def test_transient_error_is_retried(tmp_path):
    m = write_manifest(tmp_path / "m.yaml", [grasp_scene(0)])
    out = tmp_path / "out"
    out.mkdir()
    (out / "flaky-cup-0").touch()  # toy_render raises ConnectionError once
    s = run_build(str(m), str(out), pipeline=PIPELINE)
    assert s["succeeded"] == ["cup-0"] and not (out / "flaky-cup-0").exists()


_BUILD_SCRIPT = """
import sys
from flows.build import run_build
run_build(sys.argv[1], sys.argv[2], pipeline="tests.flows.toy_pipeline", workers=1)
"""


@pytest.mark.slow
def test_killed_build_restarts_to_a_complete_dataset(tmp_path):
    scenes = [goal_scene(i) for i in range(4)] + [grasp_scene(i) for i in range(2)]
    m = write_manifest(tmp_path / "m.yaml", scenes)
    out = tmp_path / "out"
    env = {**os.environ, "TOY_SLEEP": "0.5", "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", _BUILD_SCRIPT, str(m), str(out)], cwd=REPO, env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            if (out / "manifest.parquet").exists() and (read_run_manifest(out)["status"] == "succeeded").sum() >= 2:
                break
            assert proc.poll() is None, "the build ended before it could be killed"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its Prefect server die at once
        proc.wait()
    before = _rows(out)
    assert 2 <= sum(r["status"] == "succeeded" for r in before.values()) < len(scenes)

    s = run_build(str(m), str(out), pipeline=PIPELINE)
    rows = _rows(out)
    assert len(rows) == len(scenes) and all(r["status"] == "succeeded" for r in rows.values())
    done_before = [i for i, r in before.items() if r["status"] == "succeeded"]
    assert all(s["computed"][i] == [] for i in done_before), s["computed"]
    for sc in scenes:
        folder = out / "scenes" / sc["id"]
        assert (folder / "edited.txt").read_text() == f"{sc['id']} seed=0\nedited by simulated\n"
        assert not list(folder.glob(".*.tmp"))
        assert json.loads(rows[sc["id"]]["artifacts"]) == {
            "toy_edit": {"edited": "edited.txt", "edited_image": "edited.png"},
            "toy_render": {"rgb": "s0.txt", "s0": "s0.png"}}


@pytest.mark.slow
def test_dask_runner_builds_the_same_dataset(small_manifest, tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(REPO))  # Dask worker processes import the toy pipeline
    out = tmp_path / "out"
    s = run_build(str(small_manifest), str(out), runner="dask", workers=2, pipeline=PIPELINE)
    assert len(s["succeeded"]) == 4 and s["failed"] == []
    again = run_build(str(small_manifest), str(out), runner="thread", workers=2, pipeline=PIPELINE)
    assert all(v == [] for v in again["computed"].values())


def test_a_rejected_edit_is_asked_again_recorded_and_a_rerun_resumes_after_it(tmp_path):
    from tests.flows.toy_pipeline import REEDIT_PIPELINE

    m = write_manifest(tmp_path / "m.yaml", [goal_scene(0), goal_scene(1)])
    out = tmp_path / "out"
    out.mkdir()
    (out / "accept-at-mug-0").write_text("2")  # the third editor call is the first that holds
    (out / "accept-at-mug-1").write_text("5")  # never within max_edits=3
    s = run_build(str(m), str(out), pipeline=REEDIT_PIPELINE, max_edits=3)
    assert s["succeeded"] == ["mug-0"] and s["failed"] == ["mug-1"]
    rows = _rows(out)
    ok, bad = rows["mug-0"], rows["mug-1"]
    assert ok["edit_calls"] == 3 and ok["edits_rejected"] == 2 and ok["toy_judge_accepted_attempt"] == 2.0
    edits = json.loads(ok["edits"])
    assert [e["attempt"] for e in edits] == [0, 1, 2]
    assert [e["stage"] for e in edits] == ["toy_judge", "toy_judge", ""]
    assert "attempt 0 does not hold" in edits[0]["reason"] and edits[2]["reason"] == "accepted"
    folder = out / "scenes" / "mug-0"
    # Nothing is lost: each rejected edit's files are kept under attempts/<k>/.
    assert (folder / "attempts" / "0" / "edited.txt").read_text() == "attempt 0\n"
    assert (folder / "attempts" / "1" / "judged.txt").read_text() == "rejected 1\n"
    assert (folder / "edited.txt").read_text() == "attempt 2\n" and (folder / "s0.txt").exists()
    assert bad["status"] == "failed" and bad["failed_stage"] == "toy_judge"
    assert bad["edit_calls"] == 3 and bad["edits_rejected"] == 3
    assert "3 of 3 edits rejected" in bad["reason"] or "attempt 2 does not hold" in bad["reason"]

    # A rerun does not ask for the rejected edits again: with more calls allowed it goes on at the fourth.
    (out / "accept-at-mug-1").write_text("3")
    again = run_build(str(m), str(out), pipeline=REEDIT_PIPELINE, max_edits=4)
    assert again["succeeded"] == ["mug-0", "mug-1"]
    assert again["computed"]["mug-1"] == ["toy_reedit", "toy_judge"]
    rows = _rows(out)
    assert rows["mug-1"]["edit_calls"] == 4 and rows["mug-1"]["toy_judge_accepted_attempt"] == 3.0
    assert again["computed"]["mug-0"] == []  # succeeded scenes are not rebuilt


def test_local_runs_re_edit_like_the_flow(tmp_path):
    from tasks.local import run_local
    from tests.flows.toy_pipeline import REEDIT_PIPELINE

    out = tmp_path / "out"
    out.mkdir()
    (out / "accept-at-mug-0").write_text("1")
    one = run_local(goal_scene(0), out, {"max_edits": 1}, pipeline=REEDIT_PIPELINE)
    assert not one.ok and one.failed_stage == "toy_judge" and one.edit_calls == 1
    two = run_local(goal_scene(0), out, {"max_edits": 2}, pipeline=REEDIT_PIPELINE)
    assert two.ok and two.edit_calls == 2 and two.results["toy_judge"].metrics["accepted_attempt"] == 1.0
