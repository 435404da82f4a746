import json

import numpy as np
from typer.testing import CliRunner

from flows.cli import app
from flows.commands.bench_arm_hand import run_grasp, summarize


def _write(root, sid, ours):
    (root / sid).mkdir(parents=True)
    (root / sid / "grasp.json").write_text(json.dumps({"scene": sid, "methods": {"ours": ours}}))


def test_run_grasp_reads_the_banked_ours_grasp(tmp_path):
    g = {"lifted": True, "T_wr": np.eye(4).tolist(), "q_pre": [0.1] * 22, "q_post": [0.2] * 22}
    _write(tmp_path, "cup-1", g)
    got, why = run_grasp(tmp_path, "cup-1")
    assert why == "" and got["q_pre"] == [0.1] * 22 and np.array(got["T_wr"]).shape == (4, 4)


def test_run_grasp_says_why_there_is_none(tmp_path):
    _write(tmp_path, "cup-2", {"lifted": False, "reason": "no banked grasp among 144 candidates"})
    _write(tmp_path, "cup-3", {"lifted": True, "T_wr": np.eye(4).tolist(), "q_post": [0.0] * 22})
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
