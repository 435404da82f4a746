import json

import numpy as np
from typer.testing import CliRunner

from flows.cli import app
from imengine_core.evaluation.arm_hand_benchmark import run_grasp, summarize


def _write(root, sid, record):
    (root / sid).mkdir(parents=True)
    (root / sid / "grasp.json").write_text(json.dumps({"method": "ours", **record}))


def test_run_grasp_reads_the_banked_grasp_of_a_bench_workdir_or_a_build(tmp_path):
    g = {"ok": True, "candidates": 144, "T_wr": np.eye(4).tolist(), "q_pre": [0.1] * 22, "q_post": [0.2] * 22}
    _write(tmp_path, "cup-1", g)
    got, why = run_grasp(tmp_path, "cup-1")
    assert why == "" and got["q_pre"] == [0.1] * 22 and np.array(got["T_wr"]).shape == (4, 4)
    _write(tmp_path / "scenes", "cup-4", g)  # a build's OUT/scenes/<id>/grasp.json
    got, why = run_grasp(tmp_path, "cup-4")
    assert why == "" and got["q_post"] == [0.2] * 22


def test_run_grasp_says_why_there_is_none(tmp_path):
    _write(tmp_path, "cup-2", {"ok": False, "candidates": 144})
    _write(tmp_path, "cup-3", {"ok": True, "candidates": 144, "T_wr": np.eye(4).tolist(), "q_post": [0.0] * 22})
    assert run_grasp(tmp_path, "cup-9") == (None, f"no {tmp_path / 'cup-9' / 'grasp.json'}")
    got, why = run_grasp(tmp_path, "cup-2")
    assert got is None and "no banked grasp among 144" in why
    got, why = run_grasp(tmp_path, "cup-3")
    assert got is None and "no q_pre" in why


def test_summary_rates_count_only_scenes_with_a_grasp():
    rows = [{"category": "cup", "grasp": True, "lifted": True, "disturbed": False, "seconds": 1.0},
            {"category": "cup", "grasp": True, "lifted": False, "disturbed": True, "seconds": 1.0},
            {"category": "cup", "grasp": False, "lifted": False, "disturbed": False, "seconds": 1.0}]
    s = summarize(rows)
    assert s["cup"]["grasps"] == 2 and s["cup"]["lifted"] == 1 and s["cup"]["lift_rate"] == 0.5
    assert s["overall"]["no_grasp"] == 1 and s["overall"]["disturbed"] == 1


def test_runs_folder_must_exist(tmp_path):
    r = CliRunner().invoke(app, ["bench", "arm-hand", "--runs", str(tmp_path / "nope")])
    assert r.exit_code != 0 and "--runs" in r.output
