"""Goal benchmark: grid and lift-2D baselines, shared physics refinement, success bookkeeping."""

from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import Field

from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.evaluation import goal_benchmark as gb
from imengine_core.evaluation.relations import _PREDICATES, RelationResult, register_predicate
from imengine_core.geometry.se3 import make_T, rot_z
from imengine_core.physics.goal_validation import GoalValidationSettings
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene

REL = "_bench_test_on_shelf"


class _P(AssetParams):
    size: float = Field(0.05, ge=0.01, le=0.5)
    height: float = Field(0.05, ge=0.01, le=0.5)


if "_bench_test_block" not in registry():
    @register("_bench_test_block", _P)
    def _block(p: _P) -> AssetDesign:
        m = P.box([p.size, p.size, p.height], center=(0, 0, p.height / 2))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=0.2)

if REL not in _PREDICATES:
    @register_predicate(REL)
    def _on_shelf(target, anchor, state) -> RelationResult:
        # The block rests on the 10 cm shelf (bottom at the shelf top) and touches it.
        ok = abs(state.T_wo[2, 3] - 0.10) < 0.005 and "anchor" in state.touching
        return RelationResult(ok, "" if ok else "not on the shelf")


SETTINGS = GoalValidationSettings(n_candidates=16, sigma_translation=0.003, sigma_rotation_deg=1.0, seconds=1.0)


@pytest.fixture(scope="module")
def ctx(cache_dir):
    shelf = build_asset("_bench_test_block", {"size": 0.2, "height": 0.1}, cache_dir)
    block = build_asset("_bench_test_block", {"size": 0.05, "height": 0.04}, cache_dir)
    layout = SceneLayout([
        SceneObject("anchor", shelf, make_T(), fixed=True),
        SceneObject("target", block, make_T(rot_z(0.3), [0.3, 0.2, 0.0])),
    ])
    scene = SimpleNamespace(id="blk-0", relation=REL, task="goal", seed=0)
    return gb.SceneContext(scene, layout, compile_scene(layout))


def test_cube_rotations_are_the_24_distinct_proper_rotations():
    R = gb.cube_rotations()
    assert R.shape == (24, 3, 3)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    assert len({tuple(np.round(r).astype(int).ravel()) for r in R}) == 24


def test_grid_places_on_the_anchor_and_the_heuristic_picks_a_stable_contact(ctx):
    props = gb.propose_grid(ctx, gb.GridSettings(spacing=0.04))
    assert len(props) > 0
    # Only placements supported by the shelf: above its top, within its footprint plus the margin.
    z_bottom = [min((T[:3, :3] @ np.array([sx, sy, sz]) + T[:3, 3])[2]
                    for sx in (-0.025, 0.025) for sy in (-0.025, 0.025) for sz in (0.0, 0.04)) for T in props]
    assert min(z_bottom) > 0.099
    chosen, n_stable = gb.select_grid(ctx, props, validation=SETTINGS)
    assert n_stable > 0
    assert gb._anchor_contacts(ctx.sim, chosen, 0.002) > 0


def test_grid_method_succeeds_on_a_support_task(ctx):
    tr = gb.evaluate_method(ctx, "grid", SETTINGS, gb.GridSettings(spacing=0.04))
    assert tr.valid and tr.relation_ok and tr.success, tr.reason
    assert tr.method == "grid" and tr.task == "blk"


def test_ours_is_read_from_the_build_and_counts_its_editor_calls():
    ok = gb.ours_trial("mug-0", {"status": "succeeded", "edit_calls": 2, "perceive_hypotheses": 3.0,
                                 "validate_seconds": 1.5, "edit_seconds": 0.5,
                                 "edits": [{"attempt": 0, "stage": "perceive", "reason": "anchor_changed"},
                                           {"attempt": 1, "stage": "", "reason": "accepted"}]},
                       {"T_validated": np.eye(4).tolist(), "accepted": 5, "relation_ok": True},
                       {"relation_ok": 1.0})
    assert ok.success and ok.valid and ok.relation_ok and ok.edit_calls == 2 and ok.n_proposals == 3
    assert ok.seconds == pytest.approx(2.0) and ok.task == "mug"
    refused = gb.ours_trial("mug-1", {"status": "failed", "edit_calls": 3, "perceive_hypotheses": float("nan"),
                                      "reason": "3 of 3 edits rejected; last: PerceptionRejected: anchor_changed"})
    assert not refused.success and not refused.valid and "anchor_changed" in refused.reason
    relation = gb.ours_trial("mug-2", {"status": "failed", "edit_calls": 3, "reason": "RelationRejected: x"},
                             {"T_validated": np.eye(4).tolist(), "accepted": 2, "relation_ok": False})
    assert relation.valid and relation.relation_ok is False and not relation.success
    calls = gb.per_call([ok, refused, relation])
    assert calls == {"ours": (1, 8)}


def test_ours_is_not_evaluated_here(ctx):
    from imengine_core.errors import ImEngineError

    with pytest.raises(ImEngineError, match="what the build runs"):
        gb.evaluate_method(ctx, "ours", SETTINGS)


def test_lift2d_without_perception_fails_with_the_reason(ctx):
    ctx.edit, ctx.edit_error = None, "anchor_changed: test"
    tr = gb.evaluate_method(ctx, "lift2d", SETTINGS)
    assert not tr.success and not tr.valid and "anchor_changed" in tr.reason


def test_lift2d_lifts_the_mask_centroid_and_keeps_the_start_rotation(ctx):
    import mujoco

    import imengine_core  # noqa: F401
    from imengine_core.sim.render import SceneRenderer
    from imengine_core.sim.view import ViewSettings, objects_aabb, select_view

    mujoco.mj_resetData(ctx.sim.model, ctx.sim.data)  # the target back at its start pose
    mujoco.mj_forward(ctx.sim.model, ctx.sim.data)
    with SceneRenderer(ctx.sim) as r:
        s0 = r.render(select_view(objects_aabb(ctx.layout), ViewSettings(width=320, height=240)))
    ctx.edit = gb.PerceivedEdit(s0.mask("target"), s0.depth, s0.camera)
    (T,) = gb.propose_lift2d(ctx)
    np.testing.assert_allclose(T[:3, :3], ctx.T_start[:3, :3])
    true_centre = ctx.T_start[:3, 3] + ctx.T_start[:3, :3] @ np.array([0, 0, 0.02])
    # The lifted point lies on the visible surface: within the block's half-diagonal of its centre.
    assert np.linalg.norm(T[:3, 3] - ctx.T_start[:3, 3] - (true_centre - ctx.T_start[:3, 3])) < 0.045
    tr = gb.evaluate_method(ctx, "lift2d", SETTINGS)
    # A surface point taken as the centre leaves the block floating beside the shelf, not on it.
    assert not tr.success and tr.relation_ok is not True and tr.n_proposals == 1


def test_judge_rejects_an_invalid_goal(ctx):
    from imengine_core.physics.goal_validation import validate_goal

    res = validate_goal(ctx.sim, "target", [make_T(t=[0.0, 0.0, 0.05])], SETTINGS)  # inside the shelf
    ok, rel, reason = gb.judge(ctx, res)
    assert not ok and rel is None and "initial_collision" in reason


def test_summarize_counts_per_task_and_overall():
    T = [gb.GoalTrial("mug-0", "mug", "ours", True, True, True, ""),
         gb.GoalTrial("mug-1", "mug", "ours", False, True, False, "x"),
         gb.GoalTrial("tube-0", "tube", "ours", True, True, True, ""),
         gb.GoalTrial("mug-0", "mug", "grid", False, False, None, "y")]
    s = gb.summarize(T)
    assert s["ours"] == {"mug": (1, 2), "tube": (1, 1), "overall": (2, 3)}
    assert s["grid"] == {"mug": (0, 1), "overall": (0, 1)}
    assert list(s["ours"])[:2] == ["mug", "tube"]


def test_unknown_method_is_an_error(ctx):
    from imengine_core.errors import ImEngineError

    with pytest.raises(ImEngineError, match="unknown method"):
        gb.evaluate_method(ctx, "vlm", SETTINGS)
