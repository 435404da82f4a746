"""``imengine bench arm-hand``: replay lift rate of validated grasps on the xArm7 + ShadowHand.

Per grasp scene, a validated floating-hand grasp is planned, timed and replayed on the arm
(``imengine_core.trajectory.arm_hand.plan_arm_hand_grasp``): the replay lifts the object
``>= 0.15 m`` without disturbing it before the close, or not. The grasps come from
``--grasps DATASET.zarr`` (the ``grasps/`` rows a build wrote, i.e. the pipeline's banked grasps),
or, without it, from the semantics-free ``geometric`` candidates (``physics.grasp_pipeline``)
rolled out here with the floating hand: the first that is collision-free and lifts the object
``>= 0.15 m`` and holds it is given to the arm (no image edit or perception needed; the
key-fingertip contact filter, which is about the grasp's semantics, is reported as
``floating_banked`` but not required). With ``--runs DIR`` the grasps are the ``ours`` grasps
that ``imengine bench grasp --workdir DIR`` (or ``imengine grasp run --out DIR/<scene>``) banked,
read from ``DIR/<scene>/grasp.json``. Scenes without such a grasp are listed but not counted in
the rate: it is the rate over the grasps given to the arm.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from .common import bench_group, die, user_errors


def summarize(rows: list[dict]) -> dict:
    """``{category | "overall": {"grasps", "lifted", "lift_rate", "disturbed", "no_grasp", "seconds"}}``."""
    out: dict = {}
    for r in rows:
        for key in (r["category"], "overall"):
            c = out.setdefault(key, {"grasps": 0, "lifted": 0, "lift_rate": 0.0, "disturbed": 0, "no_grasp": 0,
                                     "seconds": 0.0})
            c["seconds"] = round(c["seconds"] + r["seconds"], 2)
            if not r["grasp"]:
                c["no_grasp"] += 1
                continue
            c["grasps"] += 1
            c["lifted"] += int(r["lifted"])
            c["disturbed"] += int(r["disturbed"])
    for c in out.values():
        c["lift_rate"] = round(c["lifted"] / c["grasps"], 4) if c["grasps"] else 0.0
    if "overall" in out:
        out["overall"] = out.pop("overall")  # last
    return out


def _table(summary: dict):
    from rich.table import Table

    table = Table(title="Arm-hand replay: validated grasps lifted >= 0.15 m on the xArm7 + ShadowHand")
    for col in ("Category", "Lifted/grasps", "Rate", "Disturbed", "No grasp", "Seconds"):
        table.add_column(col, justify="left" if col == "Category" else "right")
    for cat, c in summary.items():
        table.add_row(cat, f"{c['lifted']}/{c['grasps']}", f"{100 * c['lift_rate']:.1f}%", str(c["disturbed"]),
                      str(c["no_grasp"]), f"{c['seconds']:.1f}")
    return table


def first_lifting_geometric_grasp(hand, asset, T_wo, n: int, threads: int, rng):
    """The first of ``n`` geometric candidates whose floating-hand rollout is collision-free and lifts
    (``Rollout.C and Rollout.L``), or ``None``; and the number rolled out."""
    import numpy as np

    from imengine_core.physics.grasp_pipeline import geometric_candidates
    from imengine_core.physics.grasp_search import (
        GraspSearchConfig,
        GraspSimulator,
        GraspTarget,
    )
    from imengine_core.robots.retarget import RetargetResult

    sim = GraspSimulator(hand, asset, T_wo)
    cfg = GraspSearchConfig(n_threads=threads)
    X = geometric_candidates(sim, asset, T_wo, n, rng)
    # No perception target: the reward is not used here, only the hard filters.
    _, T_wr, q_pre, _ = sim.clip(X[0])
    tgt = GraspTarget(RetargetResult(T_wr, q_pre, np.zeros((21, 3)), np.zeros(21), np.zeros(5), 0.0),
                      np.repeat(T_wo[None, :3, 3], 5, axis=0))
    done = 0
    for a in range(0, n, 2 * threads):
        outs = sim.rollouts(X[a:a + 2 * threads], tgt, cfg)
        for o in outs:
            done += 1
            if o.C and o.L:
                return o, done
    return None, done


def run_grasp(runs: Path, scene_id: str) -> tuple[dict | None, str]:
    """The ``ours`` grasp (``T_wr``, ``q_pre``, ``q_post``) in ``runs/<scene_id>/grasp.json``, or
    ``None`` and why not."""
    path = Path(runs) / scene_id / "grasp.json"
    if not path.is_file():
        return None, f"no {path}"
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        return None, f"{path}: not JSON ({e})"
    row = summary.get("methods", {}).get("ours", summary)
    if not row.get("lifted"):
        return None, f"{path}: no banked grasp ({row.get('reason') or row.get('failed_stage')})"
    missing = [k for k in ("T_wr", "q_pre", "q_post") if k not in row]
    if missing:
        return None, f"{path}: ours has no {', '.join(missing)}"
    return {k: row[k] for k in ("T_wr", "q_pre", "q_post")}, ""


def arm_hand_scene_row(scene, grasps: dict | None, n_candidates: int, threads: int, hand=None,
                       robot=None, runs: Path | None = None) -> dict:
    """One scene's row: where its grasp came from, and what the arm-hand replay did with it."""
    import numpy as np

    from imengine_core.sim.layout import scene_layout
    from imengine_core.trajectory.arm_hand import HandGrasp, plan_arm_hand_grasp

    t0 = time.perf_counter()
    obj = scene_layout(scene).objects[0]
    source = "runs" if runs is not None else "dataset" if grasps is not None else "geometric"
    row = {"scene": scene.id, "category": scene.grasp_category, "source": source, "grasp": False, "lifted": False,
           "lift_height_m": 0.0, "disturbed": False, "failed_step": None, "reason": "", "bases_tried": 0,
           "timings_s": {}}
    T_wo = obj.T_wo
    if runs is not None:
        rg, why = run_grasp(runs, scene.id)
        if rg is None:
            row.update(failed_step="grasp", reason=why)
        else:
            g = HandGrasp(*(np.asarray(rg[k], float) for k in ("T_wr", "q_pre", "q_post")))
    elif grasps is not None:
        idx = np.flatnonzero(grasps["scene_id"] == scene.id)
        if idx.size == 0:
            row.update(failed_step="grasp", reason="no validated grasp for this scene in the dataset")
        else:
            i = int(idx[0])
            g = HandGrasp(grasps["T_wr"][i], grasps["q_pre"][i], grasps["q_post"][i])
            T_wo = grasps["T_wo"][i]
    else:
        tg = time.perf_counter()
        best, n = first_lifting_geometric_grasp(hand, obj.asset, T_wo, n_candidates, threads,
                                                np.random.default_rng(scene.seed))
        row["timings_s"]["grasp"] = round(time.perf_counter() - tg, 3)
        row["candidates"] = n
        if best is None:
            row.update(failed_step="grasp", reason=f"no geometric candidate lifted with the floating hand "
                                                   f"among {n}")
        else:
            g = HandGrasp.from_rollout(best)
            row.update(floating_lift_m=round(best.z_lift, 4), floating_banked=bool(best.banked))
    if row["failed_step"] is None:
        res = plan_arm_hand_grasp(obj.asset, T_wo, g, robot=robot, hand=hand)
        row.update(grasp=True, lifted=bool(res.ok), lift_height_m=round(res.lift_height, 4),
                   disturbed=bool(res.disturbed), failed_step=res.failed_step, reason=res.reason,
                   bases_tried=res.bases_tried, attempts=res.attempts)
        row["timings_s"].update(res.seconds)
    row["seconds"] = round(time.perf_counter() - t0, 2)
    return row


def register(app: typer.Typer) -> None:
    bench = bench_group(app)

    @bench.command("arm-hand")
    def arm_hand(
        manifest: Path = typer.Option(Path("assets/manifests/grasp_benchmark.yaml"), "--manifest",
                                      help="Grasp benchmark manifest (YAML)."),
        split: str = typer.Option("test", "--split", help="Manifest split: train, test or all."),
        scenes: str = typer.Option("", "--scenes", help="Comma-separated scene ids (overrides --split)."),
        grasps: Path | None = typer.Option(None, "--grasps",
                                           help="dataset.zarr whose grasps/ rows are replayed (default: a "
                                                "geometric grasp validated here per scene)."),
        runs: Path | None = typer.Option(None, "--runs",
                                         help="Folder of grasp runs (bench grasp --workdir): their banked 'ours' "
                                              "grasps are replayed."),
        n_candidates: int = typer.Option(96, "--candidates", min=1,
                                         help="Most geometric candidates rolled out per scene (without --grasps)."),
        threads: int = typer.Option(2, "--threads", min=1, help="Floating-hand rollout threads."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON with per-scene rows instead of the table."),
    ) -> None:
        """Replay validated grasps on the xArm7 + ShadowHand; print the lift rate per category."""
        import imengine_core  # noqa: F401  (headless GL before mujoco)
        from imengine_core.dataset.grasps import read_grasps
        from imengine_core.dataset.scene_manifest import load_manifest
        from imengine_core.robots.xarm7 import load_xarm7
        from imengine_core.robots.shadow_hand import load_shadow_hand

        if split not in ("train", "test", "all"):
            die(f"--split: unknown '{split}'; known: train, test, all")
        t0 = time.perf_counter()
        rows = []
        with user_errors():
            man = load_manifest(manifest)
            if scenes:
                sel = [man.scene(s.strip()) for s in scenes.split(",") if s.strip()]
            else:
                sel = [s for s in man.scenes if s.task == "grasp" and (split == "all" or s.split == split)]
            bad = [s.id for s in sel if s.task != "grasp"]
            if bad:
                die(f"--scenes: not grasp scenes: {bad}")
            if not sel:
                die(f"no grasp scenes selected from {manifest} (split '{split}')")
            if grasps is not None and not Path(grasps).is_dir():
                die(f"--grasps: no dataset at {grasps}")
            if runs is not None and not Path(runs).is_dir():
                die(f"--runs: no folder {runs}")
            if runs is not None and grasps is not None:
                die("--runs and --grasps: give one")
            table = read_grasps(grasps) if grasps is not None else None
            hand, robot = load_shadow_hand(), load_xarm7()
            for sc in sel:
                r = arm_hand_scene_row(sc, table, n_candidates, threads, hand, robot, runs)
                rows.append(r)
                if not as_json:
                    mark = "lift" if r["lifted"] else f"{r['failed_step']}: {r['reason']}"
                    typer.echo(f"{sc.id}: {mark} ({r['seconds']:.1f} s)", err=True)
        summary = summarize(rows)
        wall = time.perf_counter() - t0
        if as_json:
            typer.echo(json.dumps({"summary": summary, "rows": rows, "wall_s": round(wall, 2)}, indent=2,
                                  default=float))
            return
        from rich.console import Console

        console = Console(width=max(Console().width, 100))
        console.print(_table(summary))
        console.print(f"{len(sel)} scenes, wall time {wall:.1f} s")
