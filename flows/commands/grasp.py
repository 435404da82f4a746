"""``imengine grasp run``: one grasp scene through the whole grasp-synthesis chain.

render ``s0`` → simulated grasp edit → perception (hand mask, shared depth
alignment on the visible object, hand grounding ``T_Δ``) → retarget of the refined
21 joints to the ShadowHand → physics grasp search → functional score. Prints one
JSON object (``--json``) or a short summary; the retarget, search and functional
score are ``imengine_core.physics.grasp_pipeline`` (shared with the build's grasp stages), and writes ``s0.png``, ``edited.png``,
``hand_mask.png``, ``hand_joints.npy`` (the grounded 21 hand joints, world frame [m]) and
``grasp.json`` into ``--out``. A failing stage is reported as
``failed_stage``/``reason``, not raised.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import typer

from .common import command_group, user_errors

STAGES = ("render", "edit", "perceive", "search", "functional")
# Each method's random stream (``default_rng([scene seed + seed, stream])``), fixed per method so that
# its result does not depend on which other methods run or in what order; a variant
# (``grasp_pipeline.METHOD_VARIANTS``: ``ours-nodesc``) shares its base method's stream, so the
# ablation and its base see the same random draws and differ only by the setting.
METHOD_STREAMS = {"ours": 0, "direct": 1, "geometric": 2}


def run_grasp_scene(manifest: Path, scene_id: str, out: Path, width: int = 1200, height: int = 896,
                    n_envs: int = 24, n_iters: int = 6, n_threads: int = 2, seed: int = 0,
                    methods: tuple[str, ...] = ("ours",)) -> dict:
    """Runs the chain for one manifest grasp scene; returns the summary dict (see the module docstring).

    The top-level result fields are those of ``methods[0]``; ``summary["methods"][m]`` holds each
    method's (``ours``, ``ours-nodesc``, ``direct``, ``geometric``: ``physics.grasp_pipeline.METHODS``)
    on the same edit and perception. A method that raises gets its own row with ``failed_stage``
    and ``reason`` and the others still run; a failure before the methods (render, edit,
    perception) leaves ``summary["methods"]`` empty, with the scene's ``failed_stage``/``reason``.
    """
    import imengine_core  # noqa: F401  (headless GL before mujoco)
    import cv2
    from imengine_core.dataset.atomic import atomic_save_npy, atomic_write_json
    from imengine_core.dataset.scene_manifest import load_manifest
    from imengine_core.edit.grasp_editor import SimulatedGraspEditor
    from imengine_core.edit.prompts import grasp_prompt
    from imengine_core.perception.depth import SimulatedDepth
    from imengine_core.perception.grasp import perceive_grasp
    from imengine_core.perception.hand import SimulatedHandEstimator
    from imengine_core.physics.grasp_pipeline import (METHOD_VARIANTS, contact_counts, functional_check,
                                                      validate_grasp)
    from imengine_core.physics.grasp_search import GraspSearchConfig
    from imengine_core.sim.layout import scene_layout
    from imengine_core.sim.render import SceneRenderer
    from imengine_core.sim.scene import build_spec, compile_scene
    from imengine_core.sim.view import ViewSettings, objects_aabb, select_view
    from imengine_core.robots.shadow_hand import load_shadow_hand

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scene = load_manifest(manifest).scene(scene_id)
    summary = {"scene": scene_id, "category": scene.grasp_category, "lifted": False, "functional": False,
               "lift_height_m": 0.0, "contacts": {}, "failed_stage": None, "reason": "", "candidates": 0,
               "seconds": 0.0, "timings_s": {}, "methods": {}}
    if scene.task != "grasp":
        summary.update(failed_stage="render", reason=f"scene '{scene_id}' is a {scene.task} scene, not grasp")
        return summary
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
        editor = SimulatedGraspEditor(layout, scene.grasp_category, record_dir)
        edited = editor.edit(s0, grasp_prompt(scene.grasp_category), rng)
        png("edited.png", edited.image)
        tick(stage)

        stage = "perceive"
        gp = perceive_grasp(edited.image, edited.sidecar, s0, obj.asset, obj.T_wo, SimulatedHandEstimator(record_dir),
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
                    row.update(lifted=bool(best.L), functional=bool(fs.functional),
                               lift_height_m=round(best.z_lift, 4),
                               contacts={names[f]: int(c) for f, c in enumerate(contact_counts(best)) if c},
                               reason=fs.reason, T_wr=best.T_wr.tolist(), q_pre=best.q_pre.tolist(),
                               q_post=best.q_post.tolist(), reward=round(best.reward, 4))
            except Exception as e:  # this method's failure: a failed trial of it; the other methods still run
                row.update(lifted=False, functional=False, failed_stage=stage, reason=f"{type(e).__name__}: {e}",
                           error=True)
            row["seconds"] = round(time.perf_counter() - tm, 3)
            summary["methods"][method] = row
            if k == 0:
                summary.update({kk: vv for kk, vv in row.items() if kk != "seconds"})
        tick("search")
    except Exception as e:  # a scene's failure is data: name the stage and go on
        summary.update(failed_stage=stage, reason=f"{type(e).__name__}: {e}")
    summary["seconds"] = round(time.perf_counter() - t_start, 2)
    atomic_write_json(out / "grasp.json", summary)
    return summary


def register(app: typer.Typer) -> None:
    grp = command_group(app, "grasp", "Grasp synthesis on single scenes.")

    @grp.command("run")
    def run(
        manifest: Path = typer.Option(..., "--manifest", help="Scene manifest (YAML)."),
        scene: str = typer.Option(..., "--scene", help="Grasp scene id in the manifest."),
        out: Path = typer.Option(..., "--out", help="Folder for s0.png, edited.png, hand_mask.png, hand_joints.npy, grasp.json."),
        width: int = typer.Option(1200, "--width", min=64, help="Image width [px]."),
        height: int = typer.Option(896, "--height", min=64, help="Image height [px]."),
        n_envs: int = typer.Option(24, "--envs", min=2, help="Candidates per search iteration."),
        n_iters: int = typer.Option(6, "--iters", min=1, help="Search iterations."),
        threads: int = typer.Option(2, "--threads", min=1, help="Rollout threads."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
    ) -> None:
        """Render → edit → perceive → retarget → search → functional score for one grasp scene."""
        with user_errors():
            summary = run_grasp_scene(manifest, scene, out, width, height, n_envs, n_iters, threads)
        keys = ("scene", "lifted", "functional", "lift_height_m", "contacts", "failed_stage", "reason",
                "candidates", "seconds")
        if as_json:
            typer.echo(json.dumps({k: summary[k] for k in keys} | {"timings_s": summary["timings_s"]}))
        else:
            typer.echo(" ".join(f"{k}={summary[k]}" for k in keys))
