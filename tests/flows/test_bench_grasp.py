from typer.testing import CliRunner

from flows.cli import app
from flows.commands.bench_grasp import summarize


def _row(cat, **methods):
    return {"category": cat, "methods": {m: {"lifted": l, "functional": f, "candidates_per_s": 10.0}
                                         for m, (l, f) in methods.items()}}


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
