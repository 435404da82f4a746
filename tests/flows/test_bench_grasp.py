from typer.testing import CliRunner

from flows.cli import app
from imengine_core.evaluation.grasp_benchmark import summarize


def _row(cat, **methods):
    return {"category": cat, "methods": {m: {"lifted": lifted, "functional": functional, "candidates_per_s": 10.0}
                                         for m, (lifted, functional) in methods.items()}}


def test_summary_counts_lift_and_functional_per_category():
    rows = [_row("paper_cup", ours=(True, True), direct=(False, False)),
            _row("paper_cup", ours=(True, False), direct=(True, True)),
            _row("wine_glass", ours=(False, True), direct=(False, False))]
    s = summarize(rows, ("ours", "direct"))
    assert s["ours"]["paper_cup"] == {"lift": [2, 2], "func": [1, 2]}
    # functional counts only on a lifted grasp
    assert s["ours"]["wine_glass"] == {"lift": [0, 1], "func": [0, 1]}
    assert s["direct"]["overall"] == {"lift": [1, 3], "func": [1, 3]}
    assert s["ours"]["candidates_per_s"] == 10.0


def test_unknown_method_is_a_clear_error():
    r = CliRunner().invoke(app, ["bench", "grasp", "--methods", "ours,magic"])
    assert r.exit_code == 2 and "magic" in r.output


def test_every_selected_scene_counts_for_every_method_and_category():
    """A scene that failed before the methods (no method results) and a scene missing one method
    are failed trials of the methods concerned: full denominators, reasons kept in the rows."""
    from imengine_core.evaluation.grasp_benchmark import fill_missing

    methods = ("ours", "ours-nodesc", "direct", "geometric")
    failed = {"category": "paper_cup", "failed_stage": "perceive", "reason": "RuntimeError: no hand found",
              "methods": {}}
    partial = _row("wine_glass", ours=(True, True), direct=(True, False), geometric=(False, False))
    raised = _row("wine_glass", ours=(True, True), **{"ours-nodesc": (True, True)}, direct=(True, True),
                  geometric=(True, True))
    raised["methods"]["geometric"] = {"lifted": False, "functional": False, "failed_stage": "search",
                                      "reason": "ValueError: boom", "error": True, "candidates_per_s": 0.0}
    rows = [_row("paper_cup", **{m: (True, True) for m in methods}), failed, partial, raised]
    s = summarize(rows, methods)
    n_cat = {"paper_cup": 2, "wine_glass": 2, "overall": 4}
    for m in methods:
        for key, n in n_cat.items():
            assert s[m][key]["lift"][1] == n and s[m][key]["func"][1] == n, (m, key, s[m][key])
    assert s["ours"]["paper_cup"] == {"lift": [1, 2], "func": [1, 2]}  # the failed scene: a failed trial
    assert s["ours-nodesc"]["wine_glass"] == {"lift": [1, 2], "func": [1, 2]}  # missing on `partial`
    assert s["geometric"]["wine_glass"] == {"lift": [0, 2], "func": [0, 2]}  # raised on `raised`
    assert s["ours"]["errors"] == 1 and s["ours-nodesc"]["errors"] == 2 and s["geometric"]["errors"] == 2
    assert s["direct"]["errors"] == 1
    assert s["geometric"]["candidates_per_s"] == 10.0  # the raised trial's rate is not averaged in
    # The per-scene rows (``--json``) carry every method, with the stage and reason of a failed trial.
    filled = [fill_missing(dict(r), methods) for r in rows]
    assert all(set(methods) <= set(r["methods"]) for r in filled)
    assert filled[1]["methods"]["direct"]["failed_stage"] == "perceive"
    assert "no hand found" in filled[1]["methods"]["direct"]["reason"]
    assert filled[2]["methods"]["ours-nodesc"]["lifted"] is False
    assert filled[2]["methods"]["direct"] == partial["methods"]["direct"]  # results that ran are kept
    assert summarize(filled, methods) == s


def test_ours_nodesc_is_a_known_method():
    from imengine_core.physics.grasp_pipeline import METHOD_VARIANTS, METHODS

    assert "ours-nodesc" in METHODS
    assert METHOD_VARIANTS["ours-nodesc"] == ("ours", {"described_contacts": False})


def test_bench_json_keeps_failed_scenes_in_every_denominator(tmp_path, monkeypatch):
    """End to end through the command (the scene chain stubbed): a scene that failed in perception,
    a scene where one method raised and a scene whose chain raised are all trials of every method."""
    import json

    import imengine_core.evaluation.grasp_benchmark as grasp_benchmark

    def fake_run(manifest, scene_id, out, *a, methods=("ours",), **k):
        cat = scene_id.rsplit("-", 1)[0]
        if scene_id == "paper_cup-9":
            return {"scene": scene_id, "category": cat, "failed_stage": "perceive",
                    "reason": "RuntimeError: no hand found in the edited image", "methods": {}}
        if scene_id == "wine_glass-8":
            raise OSError("disk full")
        res = {m: {"lifted": True, "functional": True, "candidates_per_s": 5.0, "failed_stage": None, "reason": ""}
               for m in methods}
        if scene_id == "power_drill-8":
            res["ours-nodesc"] = {"lifted": False, "functional": False, "failed_stage": "search", "error": True,
                                  "reason": "ValueError: boom", "candidates_per_s": 0.0}
        return {"scene": scene_id, "category": cat, "failed_stage": None, "reason": "", "methods": res}

    monkeypatch.setattr(grasp_benchmark, "grasp_trial", fake_run)
    methods = "ours,ours-nodesc,direct,geometric"
    r = CliRunner().invoke(app, ["bench", "grasp", "--scenes", "paper_cup-8,paper_cup-9,power_drill-8,wine_glass-8",
                                 "--methods", methods, "--json", "--workdir", str(tmp_path)])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    for m in methods.split(","):
        assert out["summary"][m]["overall"]["lift"][1] == 4 and out["summary"][m]["overall"]["func"][1] == 4
        assert out["summary"][m]["paper_cup"]["lift"][1] == 2
        assert set(out["rows"][1]["methods"]) == set(methods.split(","))
    assert out["summary"]["ours"]["overall"] == {"lift": [2, 4], "func": [2, 4]}
    assert out["summary"]["ours-nodesc"]["overall"] == {"lift": [1, 4], "func": [1, 4]}
    assert out["summary"]["ours-nodesc"]["errors"] == 3 and out["summary"]["ours"]["errors"] == 2
    rows = {row["scene"]: row for row in out["rows"]}
    assert rows["paper_cup-9"]["methods"]["geometric"]["failed_stage"] == "perceive"
    assert "no hand found" in rows["paper_cup-9"]["methods"]["geometric"]["reason"]
    assert "boom" in rows["power_drill-8"]["methods"]["ours-nodesc"]["reason"]
    assert "disk full" in rows["wine_glass-8"]["reason"] and rows["wine_glass-8"]["category"] == "wine_glass"
