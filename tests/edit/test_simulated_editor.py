"""The simulated goal editor on a scene of its own: a textured box goes on top of a block."""

from __future__ import annotations

import numpy as np
import pytest

import imengine_core  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.primitives import box, checker_texture, with_box_uv
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.assets.relations import GoalRelation, register_relation, relations
from imengine_core.edit.config import EditorConfig, FaultConfig, PhotometricConfig
from imengine_core.edit.prompts import goal_prompt
from imengine_core.edit.protocol import EditedImage
from imengine_core.geometry.se3 import make_T, pose_error, rot_z
from imengine_core.sealed.record import read_record
from imengine_core.sim.contacts import max_penetration, touching
from imengine_core.sim.render import SceneRenderer
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.sim.view import ViewSettings, objects_aabb, select_view
from imengine_core.simulated.goal_editor import SimulatedGoalEditor, scaled_asset

TARGET, ANCHOR, RELATION = "_edit_test_box", "_edit_test_block", "_edit_test_on_block"
BOX = 0.06  # target cube edge [m]
BLOCK = (0.20, 0.20, 0.10)  # anchor block extents [m]
W, H = 480, 360


class _Empty(AssetParams):
    pass


def _register() -> None:
    if TARGET not in registry():
        @register(TARGET, _Empty, role="goal_target")
        def _box(p: _Empty) -> AssetDesign:
            m = with_box_uv(box([BOX] * 3), scale=1.0 / BOX)
            tex = checker_texture((0.9, 0.2, 0.1), (0.1, 0.3, 0.9), n=4)
            return AssetDesign([VisualPart(m, texture=tex)], [CollisionPart(box([BOX] * 3), convex=True)], mass=0.1)

        @register(ANCHOR, _Empty, role="goal_anchor")
        def _block(p: _Empty) -> AssetDesign:
            m = box(BLOCK, center=(0, 0, BLOCK[2] / 2))
            return AssetDesign([VisualPart(m, rgba=(0.3, 0.7, 0.35, 1.0))],
                               [CollisionPart(m, convex=True)], mass=2.0)

    if RELATION not in relations():
        def place(anchor):
            return np.eye(4)

        def sample(target, anchor, T_wa, rng):
            xy = rng.uniform(-0.04, 0.04, size=2)
            z = BLOCK[2] + BOX / 2 + 1e-4
            return T_wa @ make_T(rot_z(rng.uniform(0, 2 * np.pi)), [xy[0], xy[1], z])

        register_relation(GoalRelation(RELATION, (TARGET,), (ANCHOR,), False, place, sample))


@pytest.fixture(scope="module")
def scene(cache_dir):
    _register()
    target = build_asset(TARGET, {}, cache_dir=cache_dir)
    anchor = build_asset(ANCHOR, {}, cache_dir=cache_dir)
    layout = SceneLayout(objects=[
        SceneObject("anchor", anchor, np.eye(4), fixed=True),
        SceneObject("target", target, make_T(rot_z(0.3), [0.22, 0.12, BOX / 2 + 1e-4])),
    ])
    cam = select_view(objects_aabb(layout), ViewSettings(width=W, height=H))
    sim = compile_scene(layout)
    with SceneRenderer(sim) as r:
        s0 = r.render(cam)
    return layout, s0


def _edit(scene, tmp_path, seed=0, **cfg):
    layout, s0 = scene
    editor = SimulatedGoalEditor(layout, RELATION, tmp_path, EditorConfig(**cfg))
    out = editor.edit(s0, goal_prompt("put the box on the block"), np.random.default_rng(seed))
    return out, read_record(tmp_path)


NO_PHOTO = {"photometric": PhotometricConfig(enabled=False)}


def test_output_resolution_and_provenance_hold_no_ground_truth(scene, tmp_path):
    _, s0 = scene
    out, rec = _edit(scene, tmp_path)
    assert isinstance(out, EditedImage)
    assert out.image.shape == s0.rgb.shape and out.image.dtype == np.uint8
    assert out.sidecar["depth"].shape == s0.depth.shape
    assert not out.provenance["resized"]
    assert set(out.provenance) == {"backend", "prompt", "resized", "returned_size"}
    assert rec.task == "goal" and rec.relation == RELATION and rec.faults == ()
    assert 0.97 <= rec.scale <= 1.03
    assert rec.photometric["jpeg_quality"] == 85


def test_record_holds_a_depicted_pose_near_a_valid_goal(scene, tmp_path):
    layout, _ = scene
    errs = []
    for seed in range(3):
        _, rec = _edit(scene, tmp_path / str(seed), seed=seed, **NO_PHOTO)
        dt, dr = pose_error(rec.T_wo_goal, rec.T_wo_depicted)
        errs.append((dt, dr))
        assert np.allclose(rec.T_wa, layout.objects[0].T_wo) and np.allclose(rec.T_wa_depicted, rec.T_wa)
    dt = np.array([e[0] for e in errs])
    dr = np.array([e[1] for e in errs])
    assert np.all(dt < 0.03) and np.all(dr < 15.0)
    assert np.any(dt > 1e-4) and np.any(dr > 0.05)  # depiction error is really applied


def test_target_appears_at_depicted_pose_and_anchor_is_unchanged(scene, tmp_path):
    layout, s0 = scene
    out, rec = _edit(scene, tmp_path, seed=3, **NO_PHOTO)
    mask = rec.target_mask
    assert mask.sum() > 500
    # The depicted mask is where the target is drawn: the projection of the scaled mesh at the
    # recorded pose lands inside it, and it covers the projection's silhouette (box corners).
    pts = scaled_asset(layout.objects[1].asset, rec.scale).sample_surface(3000, seed=1)
    uv, z = s0.camera.project((rec.T_wo_depicted[:3, :3] @ pts.T).T + rec.T_wo_depicted[:3, 3])
    u, v = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    visible_depth = out.sidecar["depth"][v, u]
    front = np.abs(visible_depth - z) < 2e-3  # points on the visible side
    assert front.mean() > 0.3
    assert mask[v[front], u[front]].mean() > 0.97
    # The non-background change against s0 is the target's new and old place (and shadows).
    diff = np.abs(out.image.astype(int) - s0.rgb.astype(int)).max(axis=2) > 12
    start = s0.mask("target")
    assert (diff & mask).sum() / mask.sum() > 0.9
    assert (diff & start).sum() / start.sum() > 0.9  # removed from its start pose
    change_outside = diff & ~mask & ~start
    assert change_outside.sum() < 0.5 * mask.sum()  # shadows only
    # The anchor is where it was: identical pixels under the anchor mask, outside the target.
    anchor_vis = s0.mask("anchor") & ~mask
    same = np.abs(out.image.astype(int) - s0.rgb.astype(int)).max(axis=2)[anchor_vis] <= 2
    assert same.mean() > 0.9
    # The edited scene's depth agrees with s0 on the anchor.
    assert np.median(np.abs(out.sidecar["depth"][anchor_vis] - s0.depth[anchor_vis])) < 1e-5


def test_photometric_noise_only_on_anchor(scene, tmp_path):
    _, s0 = scene
    out, rec = _edit(scene, tmp_path, seed=4)
    anchor_vis = s0.mask("anchor") & ~rec.target_mask
    a = out.image.astype(float)[anchor_vis]
    b = s0.rgb.astype(float)[anchor_vis]
    gain = rec.photometric["exposure"] * np.asarray(rec.photometric["cast"])
    # Up to blur, noise and JPEG, the anchor is the render times the drawn gains.
    resid = a - b * gain[None, :]
    assert np.median(np.abs(resid)) < 6.0
    assert not np.array_equal(out.image, s0.rgb)


def test_deterministic_per_rng(scene, tmp_path):
    a, ra = _edit(scene, tmp_path / "a", seed=7)
    b, rb = _edit(scene, tmp_path / "b", seed=7)
    assert np.array_equal(a.image, b.image) and np.allclose(ra.T_wo_depicted, rb.T_wo_depicted)


def test_fault_anchor_altered(scene, tmp_path):
    _, s0 = scene
    out, rec = _edit(scene, tmp_path, seed=5, faults=FaultConfig(anchor_altered=True), **NO_PHOTO)
    assert rec.faults == ("anchor_altered",)
    shift = np.linalg.norm(rec.T_wa_depicted[:2, 3] - rec.T_wa[:2, 3])
    assert shift > 0.025  # centre moved by 3-5 cm (yaw about the centre adds little here)
    anchor_vis = s0.mask("anchor") & ~rec.target_mask
    changed = np.abs(out.image.astype(int) - s0.rgb.astype(int)).max(axis=2)[anchor_vis] > 12
    assert changed.mean() > 0.1
    # The target still sits on the (moved) anchor.
    rel_dep = np.linalg.inv(rec.T_wa_depicted) @ rec.T_wo_depicted
    assert rel_dep[2, 3] == pytest.approx(BLOCK[2] + BOX / 2 * rec.scale, abs=0.02)


def test_fault_image_shift(scene, tmp_path):
    clean, rc = _edit(scene, tmp_path / "a", seed=6, **NO_PHOTO)
    out, rec = _edit(scene, tmp_path / "b", seed=6, faults=FaultConfig(image_shift=True), **NO_PHOTO)
    dx, dy = rec.image_shift_px.astype(int)
    assert 8 <= np.hypot(dx, dy) <= 24.5 and rec.faults == ("image_shift",)
    assert np.allclose(rec.T_wo_depicted, rc.T_wo_depicted)
    ref = np.roll(clean.image, (dy, dx), axis=(0, 1))
    inner = (slice(30, H - 30), slice(30, W - 30))
    assert np.array_equal(out.image[inner], ref[inner])
    assert np.array_equal(rec.target_mask[inner], np.roll(rc.target_mask, (dy, dx), axis=(0, 1))[inner])


@pytest.mark.parametrize("kind", ["penetrate", "float", "unstable"])
def test_fault_infeasible_goal(scene, tmp_path, kind):
    layout, _ = scene
    _, rec = _edit(scene, tmp_path, seed=8, faults=FaultConfig(infeasible_goal=True, infeasible_kind=kind),
                   **NO_PHOTO)
    assert rec.faults == ("infeasible_goal",) and rec.infeasible == kind
    lay = SceneLayout(objects=[layout.objects[0], SceneObject(
        "target", scaled_asset(layout.objects[1].asset, rec.scale), rec.T_wo_depicted)])
    sim = compile_scene(lay)
    if kind == "penetrate":
        assert max_penetration(sim, "target") >= 0.01 and "anchor" in touching(sim, "target", tol=0.0)
        assert rec.goal_penetration_m >= 0.01
    elif kind == "float":
        assert not touching(sim, "target", tol=0.0)
        assert rec.T_wo_depicted[2, 3] > rec.T_wo_goal[2, 3] + 0.02
    else:  # tilted by 25-50 deg and clear of the block: it cannot stay where it is drawn
        tilt = np.degrees(np.arccos(np.clip(rec.T_wo_depicted[2, 2], -1, 1)))
        assert min(abs(tilt - a) for a in (0, 90, 180)) > 10  # no face of the box rests flat
        assert max_penetration(sim, "target") <= 1e-3


def test_fault_wrong_relation_rests_on_the_table_beside_the_anchor(scene, tmp_path):
    layout, s0 = scene
    _, rec = _edit(scene, tmp_path, seed=9, faults=FaultConfig(wrong_relation=1.0), **NO_PHOTO)
    assert rec.faults == ("wrong_relation",)
    lay = SceneLayout(objects=[layout.objects[0], SceneObject(
        "target", scaled_asset(layout.objects[1].asset, rec.scale), rec.T_wo_depicted)])
    sim = compile_scene(lay)
    # Physically plausible (resting on the table, upright), not on the block.
    assert not touching(sim, "target", tol=0.0) - {"table"} and max_penetration(sim, "target") <= 1e-3
    verts = layout.objects[1].asset.collision[0].vertices * rec.scale
    low = (verts @ rec.T_wo_depicted[:3, :3].T + rec.T_wo_depicted[:3, 3])[:, 2].min()
    assert low == pytest.approx(0.0, abs=1e-3)
    assert rec.target_mask.sum() > 200  # in view


def test_fault_rates_are_drawn_at_their_probabilities():
    from imengine_core.edit.config import DIFFICULTIES, FAULTS
    from imengine_core.simulated.goal_editor import draw_faults

    paper = FaultConfig(**DIFFICULTIES["paper"])
    assert 0.08 <= paper.faulty_fraction() <= 0.12  # about one edit in ten
    rng = np.random.default_rng(0)
    n = 20000
    draws = [draw_faults(paper, rng) for _ in range(n)]
    for k in FAULTS:
        rate = sum(k in d for d in draws) / n
        assert abs(rate - getattr(paper, k)) < 4 * np.sqrt(getattr(paper, k) / n) + 1e-9, k
    assert abs(sum(bool(d) for d in draws) / n - paper.faulty_fraction()) < 0.01
    assert not any(draw_faults(FaultConfig(), rng) for _ in range(100))


def test_an_edit_no_fault_hits_is_the_same_at_every_difficulty(scene, tmp_path):
    from imengine_core.edit.config import DIFFICULTIES

    a, ra = _edit(scene, tmp_path / "a", seed=7)
    # seed 7 draws no fault at the paper rates (checked here), so the edit must not change
    from imengine_core.simulated.goal_editor import draw_faults
    paper = FaultConfig(**DIFFICULTIES["paper"])
    assert draw_faults(paper, np.random.default_rng(7).spawn(1)[0]) == []
    b, rb = _edit(scene, tmp_path / "b", seed=7, faults=paper)
    assert np.array_equal(a.image, b.image) and np.allclose(ra.T_wo_depicted, rb.T_wo_depicted)


def test_make_editor_and_record_errors(scene, tmp_path):
    from imengine_core.backends import make_editor
    from imengine_core.edit.protocol import EditError, Editor
    from imengine_core.sealed.record import RecordError, decode_mask, encode_mask

    layout, _ = scene
    ed = make_editor(EditorConfig(), layout=layout, relation=RELATION, record_dir=tmp_path)
    assert isinstance(ed, SimulatedGoalEditor) and isinstance(ed, Editor)
    with pytest.raises(EditError, match="record_dir"):
        make_editor(EditorConfig(), layout=layout, relation=RELATION)
    with pytest.raises(EditError, match="target"):
        SimulatedGoalEditor(SceneLayout(objects=layout.objects[:1]), RELATION, tmp_path)
    with pytest.raises(RecordError, match="no evaluation record"):
        read_record(tmp_path / "nowhere")
    m = np.random.default_rng(0).random((37, 53)) > 0.5
    assert np.array_equal(decode_mask(encode_mask(m)), m)


def test_scenes_that_share_a_seed_draw_their_faults_independently():
    from imengine_core.edit.config import DIFFICULTIES
    from imengine_core.simulated.goal_editor import draw_faults, fault_stream, scene_key

    paper = FaultConfig(**DIFFICULTIES["paper"])
    ids = [f"{task}-{seed}" for task in ("mug", "dish1", "tube", "scissor") for seed in range(500)]
    keys = {scene_key(i) for i in ids}
    assert len(keys) == len(ids)  # ids that share a long prefix still get their own key
    # Every scene edited with the same seed [2, 1]: the faults follow the rates, not the seed.
    draws = [draw_faults(paper, fault_stream(np.random.default_rng([2, 1]), scene_key(i))) for i in ids]
    rate = sum(bool(d) for d in draws) / len(draws)
    assert abs(rate - paper.faulty_fraction()) < 0.025
    again = draw_faults(paper, fault_stream(np.random.default_rng([2, 1]), scene_key(ids[7])))
    assert again == draws[7]
