"""``imengine bench goal`` measures what ``imengine build`` produces: the same stages, settings and
re-edits, so the two agree scene by scene; a goal the build writes satisfies its relation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flows.build import run_build
from imengine_core.dataset.run_manifest import read_run_manifest

REPO = Path(__file__).resolve().parents[2]
MANIFEST = REPO / "assets" / "manifests" / "goal_benchmark.yaml"
# tube-0's first edit validates to a tube tilted out of its hole: the relation gate rejects it and
# the second edit stands; mug-0 stands at its first edit.
SCENES = ["tube-0", "mug-0"]
GOAL_STAGES = ("render", "edit", "perceive", "validate")


@pytest.mark.slow
def test_bench_goal_and_build_give_the_same_verdicts(tmp_path):
    from flows.cli import app

    res = CliRunner().invoke(app, ["bench", "goal", "--manifest", str(MANIFEST), "--scenes", ",".join(SCENES),
                                   "--methods", "ours", "--difficulty", "paper", "--json",
                                   "--workdir", str(tmp_path / "bench")])
    assert res.exit_code == 0, res.output
    bench = json.loads(res.stdout[res.stdout.index("{"):])
    verdict_bench = {r["scene"]: r["success"] for r in bench["rows"]}
    calls_bench = {r["scene"]: r["edit_calls"] for r in bench["rows"]}
    assert bench["difficulties"]["paper"]["written_goals_failing_relation"] == 0

    out = tmp_path / "build"
    run_build(str(MANIFEST), str(out), ids=SCENES, difficulty="paper", max_edits=3)
    rows = {r["id"]: r for r in read_run_manifest(out).to_dict("records")}
    # The build's verdict on the goal: it passed the goal stages (the relation gate included).
    verdict_build = {i: rows[i]["failed_stage"] not in GOAL_STAGES for i in SCENES}
    assert verdict_build == verdict_bench
    assert {i: rows[i]["edit_calls"] for i in SCENES} == calls_bench
    for i in SCENES:
        if verdict_build[i]:
            assert rows[i]["evaluate_relation_ok"] == 1.0  # no written goal fails its own task
