"""Replay lift rate of validated grasps on the xArm7 + ShadowHand (``imengine bench arm-hand``).

Per grasp scene, a validated floating-hand grasp is planned, timed and replayed on the arm
(``trajectory.arm_hand.plan_arm_hand_grasp``): the replay lifts the object ``>= 0.15 m`` without
disturbing it before the close, or not. The grasps come from a dataset's ``grasps/`` rows (the
pipeline's banked grasps), from a folder of runs (``grasp.json`` records), or, without either,
from the semantics-free ``geometric`` candidates rolled out with the floating hand: the first that
is collision-free and lifts the object ``>= 0.15 m`` is given to the arm (the key-fingertip contact
filter, which is about the grasp's semantics, is reported as ``floating_banked`` but not required).
Scenes without such a grasp are listed but not counted in the rate: it is the rate over the grasps
given to the arm.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..physics.grasp_pipeline import geometric_candidates
from ..physics.grasp_sim import GraspSimulator
from ..physics.grasp_types import GraspSearchConfig, GraspTarget
from ..physics.validated_grasp import banked_grasp
from ..robots.retarget import RetargetResult
from ..sim.layout import scene_layout
from ..trajectory.arm_hand import plan_arm_hand_grasp
from ..trajectory.arm_hand_plan import HandGrasp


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


def first_lifting_geometric_grasp(hand, asset, T_wo, n: int, threads: int, rng):
    """The first of ``n`` geometric candidates whose floating-hand rollout is collision-free and lifts
    (``Rollout.C and Rollout.L``), or ``None``; and the number rolled out."""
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
    """The banked ``ours`` grasp (``T_wr``, ``q_pre``, ``q_post``) of ``scene_id`` in a folder of runs, or
    ``None`` and why not: its ``grasp.json`` (the build's schema) in ``runs/scenes/<id>/`` (a build or
    ``imengine grasp run``) or ``runs/<id>/`` (an ``imengine bench grasp --workdir``)."""
    candidates = [Path(runs) / "scenes" / scene_id / "grasp.json", Path(runs) / scene_id / "grasp.json"]
    path = next((p for p in candidates if p.is_file()), None)
    if path is None:
        return None, f"no {candidates[-1]}"
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        return None, f"{path}: not JSON ({e})"
    grasp, why = banked_grasp(record)
    return grasp, "" if grasp is not None else f"{path}: {why}"


def arm_hand_scene_row(scene, grasps: dict | None, n_candidates: int, threads: int, hand=None,
                       robot=None, runs: Path | None = None) -> dict:
    """One scene's row: where its grasp came from, and what the arm-hand replay did with it."""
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
