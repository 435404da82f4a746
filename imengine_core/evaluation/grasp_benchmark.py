"""The grasp benchmark (paper: Table 1): one trial per scene, ours against the baselines.

A trial renders ``s0``, draws the simulated grasp edit and perceives the hand once; each method
then validates a ShadowHand grasp on the same perceived hand (``ours``: retarget + physics
search; ``ours-nodesc``: ``ours`` without snapping fingertip contact targets onto the regions the
category's description names, the regions the functional rule checks; ``direct``: the retarget
alone; ``geometric``: semantics-free sampled wrist poses). ``Lift.``: a banked grasp
(collision-free, lifted >= 0.15 m, thumb, index and middle fingertips in contact); ``Func.``: that
grasp also satisfies the category's functional rule.

A trial writes ``s0.png``, ``edited.png``, ``hand_mask.png``, ``hand_joints.npy`` (the grounded
21 hand joints, world frame [m]), each method's validated grasp in the build's ``grasp.json``
schema (``grasp.json`` for ``ours``, ``grasp-<method>.json`` for the others) and the summary
``trial.json``. A failing stage is recorded as ``failed_stage``/``reason``, not raised.

Denominators are full: every selected scene is a trial of every chosen method. A scene whose
render, edit or perception failed, or a method that raised or found no banked grasp, is a
failed trial (Lift. and Func. both fail).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

TRIAL = "trial.json"  # a trial's summary: every method's row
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


def marks(r: dict) -> str:
    """One scene's outcome per method, for the progress lines."""
    vs = r["methods"]
    if vs and not any(v.get("ran", True) for v in vs.values()):
        return f"{r.get('failed_stage')}: {r.get('reason')} (a failed trial of every method)"
    return " ".join(f"{m}=error ({v.get('failed_stage')}: {v.get('reason')})" if v.get("error")
                    else f"{m}={'lift' if v['lifted'] else 'fail'}{'+func' if v['lifted'] and v['functional'] else ''}"
                    for m, v in vs.items())


# Each method's random stream (``default_rng([scene seed + seed, stream])``), fixed per method so that
# its result does not depend on which other methods run or in what order; a variant
# (``grasp_pipeline.METHOD_VARIANTS``: ``ours-nodesc``) shares its base method's stream, so the
# ablation and its base see the same random draws and differ only by the setting.
METHOD_STREAMS = {"ours": 0, "direct": 1, "geometric": 2}


def grasp_trial(manifest: Path, scene_id: str, out: Path, width: int = 1200, height: int = 896,
                n_envs: int = 24, n_iters: int = 6, n_threads: int = 2, seed: int = 0,
                methods: tuple[str, ...] = ("ours",)) -> dict:
    """One benchmark trial of a manifest grasp scene; returns its summary dict and writes ``trial.json``.

    The top-level result fields are those of ``methods[0]``; ``summary["methods"][m]`` holds each
    method's (``ours``, ``ours-nodesc``, ``direct``, ``geometric``: ``physics.grasp_pipeline.METHODS``)
    on the same edit and perception. A method that raises gets its own row with ``failed_stage``
    and ``reason`` and the others still run; a failure before the methods (render, edit,
    perception) leaves ``summary["methods"]`` empty, with the scene's ``failed_stage``/``reason``.
    """
    from imengine_core.atomic import atomic_save_npy, atomic_write_json
    from imengine_core.backends import make_grasp_editor, make_hand_estimator
    from imengine_core.edit.prompts import grasp_prompt
    from imengine_core.evaluation.functional import functional_check
    from imengine_core.manifest.scene_manifest import load_manifest
    from imengine_core.perception.grasp import perceive_grasp
    from imengine_core.physics.grasp_pipeline import METHOD_VARIANTS, contact_counts, validate_grasp
    from imengine_core.physics.grasp_types import GraspSearchConfig
    from imengine_core.physics.validated_grasp import validated_grasp_record
    from imengine_core.robots.shadow_hand import load_shadow_hand
    from imengine_core.sim.layout import scene_layout
    from imengine_core.sim.render import SceneRenderer
    from imengine_core.sim.scene import build_spec, compile_scene
    from imengine_core.sim.view import ViewSettings, objects_aabb, select_view
    from imengine_core.simulated.depth import SimulatedDepth

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scene = load_manifest(manifest).scene(scene_id)
    summary: dict[str, Any] = {"scene": scene_id, "category": scene.grasp_category, "lifted": False,
                               "functional": False, "lift_height_m": 0.0, "contacts": {}, "failed_stage": None,
                               "reason": "", "candidates": 0, "seconds": 0.0, "timings_s": {}, "methods": {}}
    if scene.task != "grasp":
        summary.update(failed_stage="render", reason=f"scene '{scene_id}' is a {scene.task} scene, not grasp")
        return summary
    assert scene.grasp_category is not None  # a validated grasp scene has one
    rng = np.random.default_rng(scene.seed + seed)
    stage = "render"
    t = time.perf_counter()

    def tick(name: str) -> None:
        nonlocal t
        summary["timings_s"][name] = round(time.perf_counter() - t, 3)
        t = time.perf_counter()

    def png(name: str, img: np.ndarray) -> None:
        cv2.imwrite(str(out / name), np.ascontiguousarray(img[..., ::-1]) if img.ndim == 3 else img)

    try:
        layout = scene_layout(scene)
        obj = layout.objects[0]
        sim = compile_scene(layout, build_spec(layout, offscreen=(max(width, 1200), max(height, 896))))
        cam = select_view(objects_aabb(layout), ViewSettings(width=width, height=height))
        with SceneRenderer(sim) as r:
            s0 = r.render(cam)
        png("s0.png", s0.rgb)
        tick(stage)

        stage = "edit"
        record_dir = out / "record"  # sealed: read by the simulated hand estimator only
        editor = make_grasp_editor(layout=layout, category=scene.grasp_category, record_dir=record_dir)
        edited = editor.edit(s0, grasp_prompt(scene.grasp_category), rng)
        png("edited.png", edited.image)
        tick(stage)

        stage = "perceive"
        gp = perceive_grasp(edited.image, edited.sidecar, s0, obj.asset, obj.T_wo, make_hand_estimator(record_dir),
                            SimulatedDepth(), rng=rng)
        png("hand_mask.png", (gp.hand_mask * 255).astype(np.uint8))
        atomic_save_npy(out / "hand_joints.npy", gp.joints_w.astype(np.float64))  # the grounded hand [m]
        if gp.hand_mask.sum() == 0:
            raise RuntimeError("no hand found in the edited image")
        tick(stage)

        hand = load_shadow_hand()
        names = ("thumb", "index", "middle", "ring", "little", "palm")
        for k, method in enumerate(methods):
            stage = "search"
            tm = time.perf_counter()
            row = {"lifted": False, "functional": False, "lift_height_m": 0.0, "contacts": {}, "candidates": 0,
                   "candidates_per_s": 0.0, "failed_stage": None, "reason": ""}
            try:
                stream = METHOD_STREAMS[METHOD_VARIANTS.get(method, (method,))[0]]
                v = validate_grasp(hand, obj.asset, obj.T_wo, gp.joints_w, method,
                                   GraspSearchConfig(n_envs=n_envs, n_iters=n_iters, n_threads=n_threads),
                                   np.random.default_rng([scene.seed + seed, stream]), category=scene.grasp_category)
                res = v.search
                atomic_write_json(out / ("grasp.json" if method == "ours" else f"grasp-{method}.json"),
                                  validated_grasp_record(v))
                row.update(candidates=res.n_candidates, candidates_per_s=round(res.candidates_per_s, 2),
                           search_counts={"collision": res.n_collision, "lift": res.n_lift,
                                          "lift_without_contacts": res.n_lift_without_contacts,
                                          "banked": len(res.banked)})
                stage = "functional"
                if res.best is None:
                    row.update(failed_stage="search", reason=f"no banked grasp among {res.n_candidates} candidates "
                               f"({res.n_collision} collided, {res.n_lift} lifted, {res.n_lift_without_contacts} "
                               "without thumb/index/middle fingertip contact)")
                else:
                    best = res.best
                    fs = functional_check(scene.grasp_category, obj.asset, best)
                    assert fs is not None  # None only without a grasp
                    row.update(lifted=bool(best.L), functional=bool(fs.functional),
                               lift_height_m=round(best.z_lift, 4),
                               contacts={names[f]: int(c) for f, c in enumerate(contact_counts(best)) if c},
                               reason=fs.reason, T_wr=best.T_wr.tolist(), q_pre=best.q_pre.tolist(),
                               q_post=best.q_post.tolist(), reward=round(best.reward, 4))
            except Exception as e:  # noqa: BLE001 — this method's failure: a failed trial of it; the others still run
                row.update(lifted=False, functional=False, failed_stage=stage, reason=f"{type(e).__name__}: {e}",
                           error=True)
            row["seconds"] = round(time.perf_counter() - tm, 3)
            summary["methods"][method] = row
            if k == 0:
                summary.update({kk: vv for kk, vv in row.items() if kk != "seconds"})
        tick("search")
    except Exception as e:  # noqa: BLE001 — a scene's failure is data: name the stage and go on
        summary.update(failed_stage=stage, reason=f"{type(e).__name__}: {e}")
    summary["seconds"] = round(time.perf_counter() - t_start, 2)
    atomic_write_json(out / TRIAL, summary)
    return summary


