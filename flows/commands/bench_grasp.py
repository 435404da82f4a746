"""``imengine bench grasp``: the grasp benchmark (paper: Table 1), ours against the baselines.

Per scene: render, the simulated grasp edit and grasp perception run once; each method
then validates a ShadowHand grasp on the same perceived hand (``ours``: retarget +
physics search; ``ours-nodesc``: ``ours`` without snapping fingertip contact targets onto the
regions the category's description names, the regions the functional rule checks;
``direct``: the retarget alone; ``geometric``: semantics-free sampled wrist poses).
``Lift.``: a banked grasp (collision-free, lifted ≥ 0.15 m, thumb, index and middle
fingertips in contact); ``Func.``: that grasp also satisfies the category's functional rule.

Denominators are full: every selected scene is a trial of every chosen method. A scene whose
render, edit or perception failed, or a method that raised or found no banked grasp, is a
failed trial (Lift. and Func. both fail); its ``failed_stage`` and ``reason`` are kept in the
per-scene row (``--json``: ``rows[i].methods[m]``).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import typer

from .common import bench_group, die, user_errors

CATEGORIES = ("power_drill", "trigger_sprayer", "spray_bottle", "wine_glass", "paper_cup")


def method_result(r: dict, m: str) -> dict:
    """Method ``m``'s result in the scene row ``r``; a method that did not run (the scene failed
    before it: render, edit, perception) is a failed trial carrying the scene's stage and reason."""
    res = (r.get("methods") or {}).get(m)
    if res is not None:
        return res
    return {"lifted": False, "functional": False, "failed_stage": r.get("failed_stage") or "not run",
            "reason": r.get("reason") or f"method '{m}' has no result for this scene", "ran": False,
            "error": True}


def fill_missing(r: dict, methods: tuple[str, ...]) -> dict:
    """``r`` with a failed-trial entry (``method_result``) for every method in ``methods`` it lacks."""
    r["methods"] = dict(r.get("methods") or {})
    for m in methods:
        r["methods"][m] = method_result(r, m)
    return r


def summarize(rows: list[dict], methods: tuple[str, ...]) -> dict:
    """``{method: {category: {"lift": [k, n], "func": [k, n]}, "overall": ..., "candidates_per_s": x,
    "errors": e}}``.

    Every row is a trial of every method (``n`` is the number of rows of the category, for all
    methods alike): a missing or failed result counts as lift and func failed. ``errors``: trials
    without an outcome of the method (a stage before it failed, or it raised), counted as failed;
    a method that ran and banked no grasp is an ordinary failed trial, not an error.
    ``candidates_per_s``: mean over the trials where the method ran without an error.
    """
    out = {}
    for m in methods:
        row: dict = {}
        rates = []
        errors = 0
        for r in rows:
            res = method_result(r, m)
            lifted = bool(res.get("lifted"))
            func = lifted and bool(res.get("functional"))
            for key in (r["category"], "overall"):
                cell = row.setdefault(key, {"lift": [0, 0], "func": [0, 0]})
                cell["lift"][0] += int(lifted)
                cell["func"][0] += int(func)
                cell["lift"][1] += 1
                cell["func"][1] += 1
            errors += int(bool(res.get("error")))
            if not res.get("error") and "candidates_per_s" in res:
                rates.append(res["candidates_per_s"])
        row["candidates_per_s"] = round(sum(rates) / len(rates), 2) if rates else 0.0
        row["errors"] = errors
        out[m] = row
    return out


def _marks(r: dict) -> str:
    """One scene's outcome per method, for the progress lines."""
    vs = r["methods"]
    if vs and not any(v.get("ran", True) for v in vs.values()):
        return f"{r.get('failed_stage')}: {r.get('reason')} (a failed trial of every method)"
    return " ".join(f"{m}=error ({v.get('failed_stage')}: {v.get('reason')})" if v.get("error")
                    else f"{m}={'lift' if v['lifted'] else 'fail'}{'+func' if v['lifted'] and v['functional'] else ''}"
                    for m, v in vs.items())


def _table(summary: dict, cats: list[str]):
    from rich.table import Table

    table = Table(title="Grasp synthesis: lift success (Lift.) and functional grasps (Func.), successes/trials")
    table.add_column("Method")
    for c in cats + ["overall"]:
        table.add_column(f"{c}\nLift.", justify="center")
        table.add_column("Func.", justify="center")
    table.add_column("cand/s", justify="right")
    table.add_column("errors", justify="right")
    for m, row in summary.items():
        cells = []
        for c in cats + ["overall"]:
            cell = row.get(c)
            cells += [f"{cell['lift'][0]}/{cell['lift'][1]}", f"{cell['func'][0]}/{cell['func'][1]}"] if cell \
                else ["-", "-"]
        table.add_row(m, *cells, f"{row['candidates_per_s']:.1f}", str(row.get("errors", 0)))
    return table


def register(app: typer.Typer) -> None:
    bench = bench_group(app)

    @bench.command("grasp")
    def grasp(
        manifest: Path = typer.Option(Path("assets/manifests/grasp_benchmark.yaml"), "--manifest",
                                      help="Grasp benchmark manifest (YAML)."),
        methods: str = typer.Option("ours,direct,geometric", "--methods",
                                    help="Comma-separated: ours, ours-nodesc (ours without the described "
                                         "contact regions), direct, geometric."),
        split: str = typer.Option("test", "--split", help="Manifest split: train, test or all."),
        scenes: str = typer.Option("", "--scenes", help="Comma-separated scene ids (overrides --split)."),
        n_envs: int = typer.Option(24, "--envs", min=2, help="Candidates per search iteration."),
        n_iters: int = typer.Option(6, "--iters", min=1, help="Search iterations."),
        threads: int = typer.Option(2, "--threads", min=1, help="Rollout threads."),
        width: int = typer.Option(1200, "--width", min=64, help="Image width [px]."),
        height: int = typer.Option(896, "--height", min=64, help="Image height [px]."),
        workdir: Path | None = typer.Option(None, "--workdir", help="Folder for per-scene outputs and records."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON with per-scene rows instead of the table."),
    ) -> None:
        """Run the grasp benchmark and print Table 1 (categories x methods, Lift. and Func.)."""
        from imengine_core.dataset.scene_manifest import load_manifest
        from imengine_core.physics.grasp_pipeline import METHODS

        from .grasp import run_grasp_scene

        chosen = tuple(m.strip() for m in methods.split(",") if m.strip())
        bad = [m for m in chosen if m not in METHODS]
        if bad or not chosen:
            die(f"--methods: unknown {bad or 'empty list'}; known: {', '.join(METHODS)}")
        if split not in ("train", "test", "all"):
            die(f"--split: unknown '{split}'; known: train, test, all")
        t0 = time.perf_counter()
        work = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="imengine-bench-grasp-"))
        rows = []
        with user_errors():
            man = load_manifest(manifest)
            if scenes:
                sel = [man.scene(s.strip()) for s in scenes.split(",") if s.strip()]
            else:
                sel = [s for s in man.scenes if s.task == "grasp" and (split == "all" or s.split == split)]
            if not sel:
                die(f"no grasp scenes selected from {manifest} (split '{split}')")
            for sc in sel:
                try:
                    r = run_grasp_scene(manifest, sc.id, work / sc.id, width, height, n_envs, n_iters, threads,
                                        methods=chosen)
                except Exception as e:  # a scene's failure is a failed trial of every method, not the end
                    r = {"scene": sc.id, "category": sc.grasp_category, "failed_stage": "setup",
                         "reason": f"{type(e).__name__}: {e}", "methods": {}, "timings_s": {}, "seconds": 0.0}
                rows.append(fill_missing(r, chosen))
                if not as_json:
                    typer.echo(f"{sc.id}: {_marks(r)}", err=True)
        summary = summarize(rows, chosen)
        wall = time.perf_counter() - t0
        if as_json:
            keep = ("scene", "category", "failed_stage", "reason", "methods", "timings_s", "seconds")
            typer.echo(json.dumps({"summary": summary, "rows": [{k: r.get(k) for k in keep} for r in rows],
                                   "wall_s": round(wall, 2)}, indent=2, default=float))
            return
        from rich.console import Console

        cats = [c for c in CATEGORIES if any(c in row for row in summary.values())]
        console = Console(width=max(Console().width, 160))
        console.print(_table(summary, cats))
        console.print(f"{len(sel)} scenes, methods {', '.join(chosen)}, wall time {wall:.1f} s")
