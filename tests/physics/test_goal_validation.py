"""Goal validation: floating and penetrating poses are rejected for the right reason."""

import numpy as np
import pytest
from pydantic import Field

from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.geometry.se3 import make_T, rot_x
from imengine_core.physics.goal_validation import GoalValidationSettings, build_goal_validation, solve_goal_validation
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene


class _P(AssetParams):
    size: float = Field(0.05, ge=0.01, le=0.5)
    height: float = Field(0.05, ge=0.01, le=0.5)


if "_physics_block" not in registry():
    @register("_physics_block", _P)
    def _block(p: _P) -> AssetDesign:
        m = P.box([p.size, p.size, p.height], center=(0, 0, p.height / 2))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=0.2)


@pytest.fixture(scope="module")
def scene(cache_dir):
    shelf = build_asset("_physics_block", {"size": 0.2, "height": 0.1}, cache_dir)
    block = build_asset("_physics_block", {"size": 0.05, "height": 0.05}, cache_dir)
    layout = SceneLayout([
        SceneObject("anchor", shelf, make_T(), fixed=True),
        SceneObject("target", block, make_T(t=[0.3, 0.3, 0.0])),
    ])
    return compile_scene(layout)


SETTINGS = GoalValidationSettings(n_candidates=16, sigma_translation=0.003, sigma_rotation_deg=1.0, seconds=1.0)


def test_resting_goal_is_accepted(scene):
    goal = make_T(t=[0.02, 0.0, 0.1005])  # on top of the shelf
    res = solve_goal_validation(build_goal_validation(scene, "target", [goal], SETTINGS))
    assert res.ok and res.accepted > 0
    assert res.translation_drift < 0.01 and res.rotation_drift < 5
    assert "anchor" in res.touching
    assert res.candidates_per_s > 0


def test_floating_goal_falls_off(scene):
    goal = make_T(t=[0.2, 0.0, 0.25])  # beside the shelf, 25 cm up: drops to the table
    res = solve_goal_validation(build_goal_validation(scene, "target", [goal], SETTINGS))
    assert not res.ok
    assert res.rejections["fell_off"] == res.n_candidates
    assert res.rounds == 1 + SETTINGS.refine_rounds  # every refinement round tried, none accepted
    assert res.n_candidates == SETTINGS.n_candidates * res.rounds
    assert "fell_off" in res.reason


def test_penetrating_goal_is_initial_collision(scene):
    goal = make_T(t=[0.0, 0.0, 0.06])  # half inside the shelf
    res = solve_goal_validation(build_goal_validation(scene, "target", [goal], SETTINGS))
    assert not res.ok
    assert res.rejections["initial_collision"] == res.n_candidates


def test_tilted_goal_on_edge_is_unstable(scene):
    goal = make_T(rot_x(np.radians(40)), [0.0, 0.09, 0.13])  # tipped over the shelf edge
    res = solve_goal_validation(build_goal_validation(scene, "target", [goal],
                                GoalValidationSettings(n_candidates=4, sigma_translation=1e-4, sigma_rotation_deg=0.1)))
    rejected = res.rejections["unstable"] + res.rejections["fell_off"] + res.rejections["initial_collision"]
    assert rejected == res.n_candidates
    assert not res.ok


def test_estimates_are_included_and_alternatives_used(scene):
    bad = make_T(t=[0.0, 0.0, 0.06])
    good = make_T(t=[0.0, 0.0, 0.1005])
    prob = build_goal_validation(scene, "target", [bad, good], SETTINGS)
    np.testing.assert_allclose(prob.candidates[0], bad)
    np.testing.assert_allclose(prob.candidates[1], good)
    res = solve_goal_validation(prob)
    assert res.ok and prob.source[res.chosen] == 1


def test_refinement_rounds_recover_a_shallowly_penetrating_goal(scene):
    goal = make_T(t=[0.02, 0.0, 0.1 - 0.009])  # 9 mm into the shelf top: 3 sigma of the first round
    single = solve_goal_validation(build_goal_validation(
        scene, "target", [goal], GoalValidationSettings(**{**SETTINGS.__dict__, "refine_rounds": 0})))
    assert not single.ok and single.rejections["initial_collision"] == SETTINGS.n_candidates
    res = solve_goal_validation(build_goal_validation(scene, "target", [goal], SETTINGS))
    assert res.ok and res.rounds > 1
    assert res.per_candidate["round"][res.chosen] == res.rounds - 1
    assert abs(res.T_validated[2, 3] - 0.1) < 0.002  # settled on the shelf top
    assert np.linalg.norm(res.T_validated[:2, 3] - goal[:2, 3]) < 0.02  # and near the estimate


def test_refinement_serves_the_primary_hypothesis_before_an_accepted_alternative(scene):
    primary = make_T(t=[0.02, 0.0, 0.1 - 0.009])  # recoverable by the refinement rounds
    alternative = make_T(t=[-0.05, 0.05, 0.1005])  # valid at once, elsewhere on the shelf
    res = solve_goal_validation(build_goal_validation(scene, "target", [primary, alternative], SETTINGS))
    assert res.ok and res.rounds > 1
    assert res.per_candidate["source"][res.chosen] == 0
    assert np.linalg.norm(res.T_validated[:2, 3] - primary[:2, 3]) < 0.02


def test_depenetrate_pushes_a_shallow_contact_out(scene):
    from imengine_core.physics.goal_validation import depenetrate
    from imengine_core.sim.contacts import max_penetration

    start = make_T(rot_x(np.radians(2.0)), [0.02, 0.0, 0.1 - 0.003])  # 3-4 mm into the shelf top, tipped 2 deg
    out = depenetrate(scene, "target", start[None], SETTINGS)[0]
    scene.set_object_pose("target", out)
    assert max_penetration(scene, "target") <= SETTINGS.max_initial_penetration
    assert 0.001 < out[2, 3] - start[2, 3] < 0.006  # lifted by about the depth it was in
    assert np.linalg.norm(out[:2, 3] - start[:2, 3]) < 0.002  # not thrown sideways


def test_refinement_pushes_shallow_contacts_out_when_sampling_alone_fails(scene):
    goal = make_T(t=[0.02, 0.0, 0.1 - 0.004])  # 4 mm into the shelf top
    tight = {**SETTINGS.__dict__, "sigma_translation": 2e-4, "sigma_rotation_deg": 0.05, "refine_rounds": 2}
    off = solve_goal_validation(build_goal_validation(
        scene, "target", [goal], GoalValidationSettings(**{**tight, "depenetrate_max": 0.0})))
    assert not off.ok and off.rejections["initial_collision"] == off.n_candidates
    res = solve_goal_validation(build_goal_validation(scene, "target", [goal], GoalValidationSettings(**tight)))
    assert res.ok and res.rounds == 2  # the first round is the paper's: no push-out there
    assert res.per_candidate["round"][res.chosen] == 1 and res.per_candidate["pushed_out"][res.chosen]
    assert abs(res.T_start[2, 3] - 0.1) < 0.0015 and abs(res.T_validated[2, 3] - 0.1) < 0.002
