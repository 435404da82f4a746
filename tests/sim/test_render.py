"""Renderer: depth lands on the mesh surface, segmentation matches the mesh projection,
renders are deterministic, the view fills 0.425 of the image, and ``imengine render`` works."""

from __future__ import annotations

import cv2
import numpy as np
import open3d as o3d
import pytest
import yaml
from pydantic import Field, ValidationError
from typer.testing import CliRunner

import imengine_core  # noqa: F401  (MUJOCO_GL before mujoco)
from imengine_core.assets import primitives as P
from imengine_core.assets.asset import Asset, AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.assets.relations import GoalRelation, register_relation, relations
from imengine_core.dataset.scene_files import SceneFileNames, load_rendered_scene, save_rendered_scene
from imengine_core.geometry.camera import Camera, backproject_world
from imengine_core.geometry.se3 import make_T
from imengine_core.sim.layout import resting_pose
from imengine_core.sim.render import SceneRenderer
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.sim.view import ViewSettings, objects_aabb, select_view, view_axes

KIND = "_test_box"
RELATION = "_test_render_beside"


class _BoxParams(AssetParams):
    width: float = Field(0.08, ge=0.02, le=0.3)
    depth: float = Field(0.10, ge=0.02, le=0.3)
    height: float = Field(0.12, ge=0.02, le=0.3)


def _box_with_knob(p: _BoxParams) -> AssetDesign:
    """A textured box with a cylindrical knob on top (two visual parts, both convex)."""
    body = P.box([p.width, p.depth, p.height], center=(0, 0, p.height / 2))
    knob = P.cylinder(0.25 * min(p.width, p.depth), 0.03, center=(0, 0, p.height + 0.015))
    tex = P.checker_texture((0.9, 0.85, 0.2), (0.2, 0.3, 0.8), n=6)
    return AssetDesign(
        visual=[VisualPart(P.with_box_uv(body, scale=8.0), texture=tex), VisualPart(knob, rgba=(0.8, 0.2, 0.2, 1))],
        collision=[CollisionPart(body, convex=True), CollisionPart(knob, convex=True)],
        mass=0.3,
    )


if KIND not in registry():
    register(KIND, _BoxParams, role="any")(_box_with_knob)
if RELATION not in relations():
    register_relation(GoalRelation(
        name=RELATION, target_kinds=(KIND,), anchor_kinds=(KIND,), needs_wall=False,
        place_anchor=lambda anchor: resting_pose(anchor, 0.0, np.zeros(2)),
        sample_goal=lambda target, anchor, T_wa, rng: T_wa @ make_T(t=[0.0, 0.2, 0.0]),
    ))


def _surface_distance(mesh, points: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def _visual_only_asset(kind: str) -> Asset:
    """The kind's default design as an asset without convex decomposition: rendering
    uses only the visual meshes, and skipping CoACD keeps this test fast for every kind."""
    gen = registry()[kind]
    try:
        params = gen.params_model()
    except ValidationError:  # a kind without defaults for every field
        params = gen.params_model.sample(np.random.default_rng(0))
    design = gen.fn(params)
    return Asset(kind, params.model_dump(mode="json"), "", design.visual, [], design.mass,
                 design.annotations, np.asarray(design.rest_rotation, dtype=float))


def _projected_mask(camera: Camera, mesh, T_wo: np.ndarray) -> np.ndarray:
    """Silhouette of ``mesh`` at ``T_wo``: every projected triangle filled (sub-pixel precision)."""
    uv, z = camera.project(np.asarray(mesh.vertices) @ T_wo[:3, :3].T + T_wo[:3, 3])
    assert np.all(z > 0)
    img = np.zeros((camera.height, camera.width), np.uint8)
    shift = 4
    # fillPoly's integer coordinates are pixel centres (u = col + 0.5).
    pts = np.round((uv - 0.5) * (1 << shift)).astype(np.int32)
    for f in np.asarray(mesh.faces):
        cv2.fillPoly(img, [pts[f]], 1, lineType=cv2.LINE_8, shift=shift)
    return img.astype(bool)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.mark.parametrize("kind", sorted(k for k in registry() if k != "mesh"))
def test_depth_backprojects_onto_mesh_surface(kind):
    asset = _visual_only_asset(kind)
    T_wo = resting_pose(asset, 0.0, np.zeros(2))
    layout = SceneLayout([SceneObject("object", asset, T_wo, fixed=True)])  # no collision: no mass
    sim = compile_scene(layout)
    camera = select_view(objects_aabb(layout))
    assert (camera.width, camera.height) == (1200, 896)
    with SceneRenderer(sim) as r:
        view = r.render(camera)
    mask = view.mask("object")
    assert mask.sum() > 500, f"{kind}: object barely visible ({mask.sum()} px)"
    p_w = backproject_world(view.depth, view.camera, mask)
    assert len(p_w) == mask.sum()  # every object pixel has a depth
    mesh = asset.mesh.copy().apply_transform(T_wo)
    d = _surface_distance(mesh, p_w)
    assert np.median(d) < 1e-3, f"{kind}: median distance {np.median(d) * 1e3:.3f} mm"
    assert np.all(view.depth[view.seg == 0] == 0)  # background carries no depth


@pytest.fixture(scope="module")
def two_object_scene():
    anchor = build_asset(KIND, {})
    target = build_asset(KIND, {"width": 0.05, "depth": 0.05, "height": 0.08})
    T_wa = resting_pose(anchor, 0.3, np.zeros(2))
    # Beside the anchor, across the view: nothing occludes either object.
    T_wo = resting_pose(target, 1.0, np.array([0.0, 0.22]))
    layout = SceneLayout([SceneObject("anchor", anchor, T_wa, fixed=True), SceneObject("target", target, T_wo)])
    sim = compile_scene(layout)
    camera = select_view(objects_aabb(layout))
    renderer = SceneRenderer(sim)
    yield layout, sim, camera, renderer
    renderer.close()


def test_segmentation_ids_and_anchor_mask_matches_mesh_projection(two_object_scene):
    layout, sim, camera, renderer = two_object_scene
    view = renderer.render(camera)
    ids = view.object_ids
    assert ids["anchor"] == 3 and ids["target"] == 4 and ids["table"] == 1
    assert set(np.unique(view.seg)) == {0, 1, 3, 4}
    for obj in layout.objects:
        proj = _projected_mask(camera, obj.asset.mesh, obj.T_wo)
        iou = _iou(proj, view.mask(obj.name))
        assert iou > 0.98, f"{obj.name}: IoU {iou:.4f}"
    # The anchor stands left of the target: the camera's right is world +y.
    cols_a = np.nonzero(view.mask("anchor"))[1].mean()
    cols_t = np.nonzero(view.mask("target"))[1].mean()
    assert cols_t > cols_a


def test_render_is_deterministic(two_object_scene):
    _, sim, camera, renderer = two_object_scene
    small = Camera(K=camera.K * np.array([[0.5], [0.5], [1.0]]), T_cw=camera.T_cw, width=600, height=448)
    a, b = renderer.render(small), renderer.render(small)
    with SceneRenderer(sim) as other:
        c = other.render(small)
    for x in (b, c):
        assert np.array_equal(a.rgb, x.rgb) and np.array_equal(a.depth, x.depth) and np.array_equal(a.seg, x.seg)


def test_render_many_cameras_and_empty_background(two_object_scene):
    layout, _, camera, _ = two_object_scene
    empty = SceneLayout([SceneObject("anchor", layout.objects[0].asset, layout.objects[0].T_wo, fixed=True)],
                        table=None)
    sim = compile_scene(empty)
    assert "table" not in sim.object_ids
    settings = ViewSettings(width=320, height=240)
    aabb = objects_aabb(empty)
    with SceneRenderer(sim) as r:
        views = [r.render(select_view(aabb, ViewSettings(yaw_deg=yaw, width=320, height=240)))
                 for yaw in (0, 90, 180, 270)]
    for v in views:
        assert set(np.unique(v.seg)) == {0, 3}
        bg = v.seg == 0
        assert np.all(v.depth[bg] == 0) and np.all(v.depth[~bg] > 0)
        grey = v.rgb[bg].astype(float)
        chroma = np.abs(grey - grey.mean(axis=1, keepdims=True)).max(axis=1)
        assert grey.mean() > 150 and np.percentile(chroma, 99) < 12  # light, neutral (edges are antialiased)
    assert views[0].rgb.shape == (settings.height, settings.width, 3)
    assert not np.array_equal(views[0].seg, views[1].seg)


def test_render_over_a_background_matches_the_skybox_render(two_object_scene):
    """An opaque object's colour pass laid over the empty view by its coverage is the skybox render (to a level)."""
    import mujoco

    from imengine_core.errors import SimulationError

    layout, _, camera, _ = two_object_scene
    obj = layout.objects[1]
    sim = compile_scene(SceneLayout([SceneObject("target", obj.asset, obj.T_wo)], table=None))
    small = Camera(K=camera.K * np.array([[0.25], [0.25], [1.0]]), T_cw=camera.T_cw, width=300, height=224)
    adr = int(sim.model.jnt_qposadr[0])
    with SceneRenderer(sim) as r:
        ref = r.render(small)
        sim.data.qpos[adr:adr + 3] += 100.0  # out of view: the skybox alone
        mujoco.mj_forward(sim.model, sim.data)
        sky = r.render(small).rgb
        sim.data.qpos[adr:adr + 3] -= 100.0
        mujoco.mj_forward(sim.model, sim.data)
        over = r.render(small, background=sky)
        checker = np.where(((np.indices(sky.shape[:2]).sum(0) // 8) % 2)[..., None] == 1, 40, 220).astype(np.uint8)
        on_checker = r.render(small, background=np.repeat(checker, 3, axis=2))
        with pytest.raises(SimulationError, match="background"):
            r.render(small, background=sky[:-1])
    obj_px = ref.seg == sim.object_ids["target"]
    assert obj_px.sum() > 500
    assert np.abs(over.rgb.astype(int) - ref.rgb.astype(int)).max() <= 1
    assert np.array_equal(over.depth, ref.depth) and np.array_equal(over.seg, ref.seg)
    # Away from the object the background shows as given; inside it, the object's colours.
    far = ~cv2.dilate(obj_px.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.array_equal(on_checker.rgb[far], np.repeat(checker, 3, axis=2)[far])
    inner = cv2.erode(obj_px.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.array_equal(on_checker.rgb[inner], ref.rgb[inner])


def test_oversized_camera_and_non_square_pixels_are_rejected(two_object_scene):
    _, _, camera, renderer = two_object_scene
    from imengine_core.errors import SimulationError

    with pytest.raises(SimulationError, match="offscreen buffer"):
        renderer.render(Camera(K=camera.K, T_cw=camera.T_cw, width=2000, height=896))
    K = camera.K.copy()
    K[0, 0] *= 1.1
    with pytest.raises(SimulationError, match="square pixels"):
        renderer.render(Camera(K=K, T_cw=camera.T_cw, width=1200, height=896))


@pytest.mark.parametrize("aabb", [
    [[-0.05, -0.05, 0.0], [0.05, 0.05, 0.2]],   # tall: vertical extent limits
    [[-0.1, -0.4, 0.0], [0.1, 0.4, 0.1]],       # wide: horizontal extent limits
    [[-0.2, -0.15, 0.0], [0.3, 0.1, 0.25]],
])
def test_view_fills_0425_of_the_limiting_dimension(aabb):
    aabb = np.asarray(aabb, dtype=float)
    s = ViewSettings()
    cam = select_view(aabb, s)
    assert (cam.width, cam.height) == (1200, 896)
    assert abs(cam.fovy_deg - 50.0) < 1e-9
    corners = np.array([[x, y, z] for x in aabb[:, 0] for y in aabb[:, 1] for z in aabb[:, 2]])
    uv, z = cam.project(corners)
    assert np.all(z > 0)
    fill = max(np.ptp(uv[:, 0]) / cam.width, np.ptp(uv[:, 1]) / cam.height)
    # The distances are solved for the extents at the box centre; perspective makes
    # the near corners a little larger.
    assert 0.40 < fill < 0.50, fill
    # Looking at the centre along yaw 180, pitch 45: the centre projects to the image centre.
    uvc, _ = cam.project(aabb.mean(axis=0)[None])
    assert np.allclose(uvc[0], [600, 448], atol=1e-6)
    fwd = cam.T_wc[:3, 2]
    assert np.allclose(fwd, [-np.sqrt(0.5), 0.0, -np.sqrt(0.5)], atol=1e-9)
    assert np.allclose(view_axes(180, 45)[0], [0, 1, 0], atol=1e-12)


def test_view_distance_grows_with_the_scene():
    small = select_view(np.array([[-0.05, -0.05, 0], [0.05, 0.05, 0.1]]))
    big = select_view(np.array([[-0.1, -0.1, 0], [0.1, 0.1, 0.2]]))
    d_small = np.linalg.norm(small.T_wc[:3, 3] - [0, 0, 0.05])
    d_big = np.linalg.norm(big.T_wc[:3, 3] - [0, 0, 0.1])
    assert d_big == pytest.approx(2 * d_small)
    with pytest.raises(ValueError, match="aabb"):
        select_view(np.zeros((2, 3)))


def test_scene_files_round_trip(two_object_scene, tmp_path):
    _, _, camera, renderer = two_object_scene
    small = Camera(K=camera.K * np.array([[0.25], [0.25], [1.0]]), T_cw=camera.T_cw, width=300, height=224)
    view = renderer.render(small)
    paths = save_rendered_scene(view, tmp_path)
    assert sorted(p.name for p in paths.values()) == ["camera.json", "depth0.npy", "s0.png", "seg0.png"]
    back = load_rendered_scene(tmp_path)
    assert np.array_equal(back.rgb, view.rgb) and np.array_equal(back.seg, view.seg)
    assert back.depth.dtype == np.float32 and np.array_equal(back.depth, view.depth)
    assert np.allclose(back.camera.K, view.camera.K) and np.allclose(back.camera.T_cw, view.camera.T_cw)
    assert back.object_ids == view.object_ids
    tagged = save_rendered_scene(view, tmp_path, SceneFileNames.tagged("edited"))
    assert tagged["rgb"].name == "edited.png"
    assert not list(tmp_path.glob(".*.tmp"))


def _manifest(tmp_path):
    scenes = [{
        "id": "beside-1", "task": "goal", "target": {"asset": KIND, "params": {"width": 0.05}},
        "anchor": {"asset": KIND}, "relation": RELATION, "seed": 3,
    }]
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"name": "t", "scenes": scenes}))
    return path


def test_render_command(tmp_path):
    from flows.cli import app

    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["render", "--manifest", str(_manifest(tmp_path)), "--scene", "beside-1",
                                   "--out", str(out), "--width", "320", "--height", "240"])
    assert res.exit_code == 0, res.output
    printed = [line for line in res.output.splitlines() if line.strip()]
    assert sorted(p.rsplit("/", 1)[1] for p in printed) == ["camera.json", "depth0.npy", "s0.png", "seg0.png"]
    view = load_rendered_scene(out)
    assert view.rgb.shape == (240, 320, 3)
    assert {view.object_ids["anchor"], view.object_ids["target"]} <= set(np.unique(view.seg))


@pytest.mark.parametrize("args, message", [
    (["--scene", "nope"], "no scene 'nope'"),
    (["--scene", "beside-1", "--manifest", "/nonexistent.yaml"], "manifest file not found"),
])
def test_render_command_errors(tmp_path, args, message):
    from flows.cli import app

    base = ["render", "--manifest", str(_manifest(tmp_path)), "--out", str(tmp_path / "o")]
    res = CliRunner().invoke(app, base + args)
    assert res.exit_code == 2
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0]
