import time

import numpy as np
import pytest

from imengine_core.edit.photometric import corrupt
from imengine_core.geometry.hopf import hopf_grid
from imengine_core.geometry.se3 import pose_error
from imengine_core.perception.alignment import align_depth, visible_anchor_mask
from imengine_core.perception.pose import PoseConfig, RenderCompareConfig, estimate_pose, render_templates
from imengine_core.perception.segmentation import AppearanceModel, mask_iou, segment_target_classic
from imengine_core.simulated.depth import SimulatedDepth


@pytest.fixture(scope="module")
def edited(goal_scene):
    img, _ = corrupt(goal_scene.goal.rgb, np.random.default_rng(1))
    return img


@pytest.fixture(scope="module")
def templates(goal_scene):
    g = goal_scene
    return render_templates(g.target, float(g.camera.K[0, 0]), 0.45, hopf_grid(), R_wc=g.camera.T_wc[:3, :3])


def test_templates_have_known_pose(templates, goal_scene):
    assert len(templates) == 48
    t = templates[5]
    assert t.mask.sum() > 1000
    # The template depth is the mesh seen under T_co: its points lie on the mesh.
    from imengine_core.geometry.camera import backproject
    from imengine_core.geometry.se3 import inv_T, transform_points

    p_o = transform_points(inv_T(t.T_co), backproject(t.depth, t.K, t.mask))
    import open3d as o3d

    mesh = goal_scene.target.mesh
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(p_o.astype(np.float32))).numpy()
    assert np.percentile(d, 90) < 0.001


def test_classic_segmentation_iou(goal_scene, edited, templates):
    g = goal_scene
    bg = ~g.s0.mask("target")
    app = AppearanceModel([t.rgb for t in templates[::4]], [t.mask for t in templates[::4]], g.s0.rgb, bg)
    mask = segment_target_classic(edited, g.s0.rgb, g.s0.mask("target"), app)
    iou = mask_iou(mask, g.goal.mask("target"))
    assert iou >= 0.9, iou


def test_pose_from_simulated_aligned_depth(goal_scene, edited):
    g = goal_scene
    fg = g.goal.mask("target")
    dm = SimulatedDepth().estimate(edited, {"depth": g.goal.depth}, np.random.default_rng(0))
    al = align_depth(dm, g.s0.depth, visible_anchor_mask(g.s0.mask("anchor"), fg))
    assert al.accepted
    t0 = time.perf_counter()
    res = estimate_pose(edited, fg, al.apply(dm), g.camera, g.target, PoseConfig())
    elapsed = time.perf_counter() - t0
    print(f"pose: {elapsed:.2f} s {res.timings}")
    assert res.provider == "render_compare"  # SIFT poses start the search; render-and-compare ranks
    assert 1 <= len(res.hypotheses) <= 3
    assert all(a.score >= b.score for a, b in zip(res.hypotheses, res.hypotheses[1:], strict=False))
    dt, dr = pose_error(res.best.T_wo, g.T_wo_goal)
    print(f"pose error: {dt * 1000:.2f} mm, {dr:.2f} deg")
    assert dt < 0.003 and dr < 2.0, (dt, dr)
    # Time per scene is a benchmark figure (`imengine bench perception`), not a test: the
    # machine's load decides it.


def test_auto_renders_templates_only_where_features_can_match(goal_scene, edited, monkeypatch):
    """``auto``: a quarter of the grid first, the rest only when it matches; none for a plain target."""
    import dataclasses

    from imengine_core.perception import pose

    g = goal_scene
    fg = g.goal.mask("target")
    calls: list[int] = []  # the Hopf-grid index of each template rendered
    template = pose.PoseSearchState.template

    def counting(self, m):
        calls.append(m)
        return template(self, m)

    monkeypatch.setattr(pose.PoseSearchState, "template", counting)
    # One process, so that every template is rendered where it is counted; the templates are the
    # point here, not the ranking.
    cfg = PoseConfig(render_compare=RenderCompareConfig(candidates=0), processes=1)
    sift = estimate_pose(edited, fg, g.goal.depth, g.camera, g.target, dataclasses.replace(cfg, provider="sift"))
    assert calls == list(range(48))
    calls.clear()
    # Here the sticker's best template of the spread quarter has fewer than the 6 SIFT matches
    # ``auto`` asks for (the best of all 48 has 12; the pose is the same without them): the rest
    # is rendered only when fewer are enough.
    estimate_pose(edited, fg, g.goal.depth, g.camera, g.target, cfg)
    assert calls == list(range(0, 48, 4))
    calls.clear()
    few = dataclasses.replace(cfg, templates=dataclasses.replace(cfg.templates, min_matches=3))
    auto = estimate_pose(edited, fg, g.goal.depth, g.camera, g.target, few)
    assert calls[:12] == list(range(0, 48, 4)) and sorted(calls) == list(range(48))
    assert auto.timings["templates"] > 0 and auto.timings["matching"] > 0
    calls.clear()
    plain = dataclasses.replace(g.target, visual=[dataclasses.replace(v, texture=None) for v in g.target.visual])
    res = estimate_pose(edited, fg, g.goal.depth, g.camera, plain, cfg)
    assert calls == [] and "templates" not in res.timings
    assert sift.best.provider == "sift"



@pytest.fixture(scope="module")
def hanger_scene(tmp_path_factory):
    """Benchmark scene hanger-3 (a blue wire hanger with its shadow on the wall), rendered and edited."""
    from pathlib import Path

    from imengine_core.manifest.scene_manifest import load_manifest
    from tasks.local import run_local

    root = Path(__file__).resolve().parents[2]
    scene = load_manifest(root / "assets/manifests/goal_benchmark.yaml").scene("hanger-3").model_dump(mode="json")
    out = tmp_path_factory.mktemp("hanger")
    run = run_local(scene, out, {}, only=("render", "edit"))
    assert run.ok, run.reason
    return scene, run.folder, out


def test_hanger_mask_iou(hanger_scene):
    """The wire is segmented at about its own width, without its cast shadow (IoU was 0.30 before)."""
    from imengine_core.perception.goal import segment_goal_target
    from imengine_core.sealed.record import read_record
    from tasks.scene_state import edited_of, layout_of, s0_of

    scene, folder, out = hanger_scene
    target = next(o.asset for o in layout_of(scene).objects if o.name == "target")
    image = edited_of(folder)
    mask = segment_goal_target(image, s0_of(folder), target)
    truth = read_record(out / "evaluation" / scene["id"]).target_mask  # evaluation side only
    iou = mask_iou(mask, truth)
    print(f"hanger-3 mask IoU {iou:.3f}")
    assert iou >= 0.7, iou
