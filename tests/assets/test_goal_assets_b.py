"""Goal assets and relations, part B: tube_in_rack, scissors_on_bar, bottle_on_rack, bottle_in_cell.

Every check runs the real simulator: sampled goals must settle (2 s under
gravity) and satisfy their predicate, obviously wrong poses must not, and each
target must rest still on the bare table.
"""

from __future__ import annotations

import numpy as np
import pytest

import imengine_core  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from imengine_core.assets.registry import build_asset, get_generator
from imengine_core.assets.relations import get_relation
from imengine_core.errors import AssetError
from imengine_core.evaluation.relations import RelationState, check_relation
from imengine_core.geometry.se3 import make_T, rot_x, rot_z
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.sim.settle import settle

MAX_DRIFT_M, MAX_DRIFT_DEG, MAX_PEN_M = 5e-3, 3.0, 1e-3

# relation -> (target kind, anchor kind, rotation used to break the relation)
CASES = {
    "tube_in_rack": ("test_tube", "tube_rack", rot_x(np.pi / 2)),
    "scissors_on_bar": ("scissors", "holder_bar", rot_z(np.pi / 2)),
    "bottle_on_rack": ("wine_bottle", "wine_rack_1", rot_z(np.pi / 2)),
    "bottle_in_cell": ("wine_bottle", "wine_rack_2", rot_z(np.pi / 2)),
}


class Setup:
    """One compiled scene per relation and params draw: fixed anchor, free target."""

    def __init__(self, relation: str, cache_dir: str, params_seed: int | None = None):
        self.relation = get_relation(relation)
        tk, ak, self.R_break = CASES[relation]
        tp = ap = None
        if params_seed is not None:
            prng = np.random.default_rng(params_seed)
            tp = get_generator(tk).params_model.sample(prng)
            ap = get_generator(ak).params_model.sample(prng)
        self.target = build_asset(tk, tp, cache_dir=cache_dir)
        self.anchor = build_asset(ak, ap, cache_dir=cache_dir)
        self.T_wa = self.relation.place_anchor(self.anchor)
        self.scene = compile_scene(SceneLayout([
            SceneObject("anchor", self.anchor, self.T_wa, fixed=True),
            SceneObject("target", self.target, np.eye(4)),
        ]))

    def check(self, T_wo: np.ndarray, touching: frozenset[str]):
        return check_relation(self.relation.name, self.target, self.anchor, RelationState(T_wo, self.T_wa, touching))

    def settle_and_check(self, T_wo: np.ndarray):
        res = settle(self.scene, "target", T_wo, 2.0)
        return res, self.check(res.T_end, res.touching)


@pytest.fixture(scope="module", params=sorted(CASES))
def setup(request, cache_dir) -> Setup:
    return Setup(request.param, cache_dir)


def _assert_valid_goal(s: Setup, seed: int) -> None:
    T = s.relation.sample_goal(s.target, s.anchor, s.T_wa, np.random.default_rng(seed))
    res, rel = s.settle_and_check(T)
    label = f"{s.relation.name} seed {seed}"
    assert res.initial_penetration < MAX_PEN_M, f"{label}: starts in collision {res.initial_penetration:.4f} m"
    assert res.translation_drift < MAX_DRIFT_M, f"{label}: drift {res.translation_drift * 1000:.1f} mm"
    assert res.rotation_drift < MAX_DRIFT_DEG, f"{label}: drift {res.rotation_drift:.1f} deg"
    assert rel.ok, f"{label}: {rel.reason} {rel.details}"


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_sampled_goals_settle_and_satisfy_predicate(setup: Setup, seed: int):
    _assert_valid_goal(setup, seed)


def test_goals_vary_with_the_seed(setup: Setup):
    Ts = [setup.relation.sample_goal(setup.target, setup.anchor, setup.T_wa, np.random.default_rng(i))
          for i in range(4)]
    spread = max(np.linalg.norm(a - b) for a in Ts for b in Ts)
    assert spread > 1e-3


@pytest.mark.parametrize("breaker", ["below", "rotated"])
def test_perturbed_goals_fail(setup: Setup, breaker: str):
    T = setup.relation.sample_goal(setup.target, setup.anchor, setup.T_wa, np.random.default_rng(7))
    if breaker == "below":
        T_bad = T.copy()
        T_bad[2, 3] -= 0.05
    else:
        c = T[:3, :3] @ setup.target.annotations.points["com"] + T[:3, 3]
        T_bad = make_T(setup.R_break @ T[:3, :3], c + setup.R_break @ (T[:3, 3] - c))
    direct = setup.check(T_bad, frozenset({"anchor"}))
    assert not direct.ok, f"{breaker}: {direct.details}"
    # The predicate reads the pose, not only contacts: a correct pose with the same contacts passes.
    assert setup.check(T, frozenset({"anchor"})).ok


def test_target_rests_on_the_table(setup: Setup):
    tgt = setup.target
    scene = compile_scene(SceneLayout([SceneObject("target", tgt, np.eye(4))]))
    R = tgt.rest_rotation
    low = min((h.vertices @ R.T)[:, 2].min() for h in tgt.collision)
    res = settle(scene, "target", make_T(R, [0.0, 0.0, 5e-4 - low]), 2.0)
    assert res.initial_penetration < MAX_PEN_M
    assert res.translation_drift < MAX_DRIFT_M, f"{tgt.kind}: {res.translation_drift * 1000:.1f} mm"
    assert res.rotation_drift < MAX_DRIFT_DEG, f"{tgt.kind}: {res.rotation_drift:.1f} deg"
    assert res.touching == frozenset({"table"})


@pytest.mark.parametrize("relation", sorted(CASES))
@pytest.mark.parametrize("params_seed", [11, 12, 13])
def test_random_params_give_valid_relations(relation: str, params_seed: int, cache_dir):
    s = Setup(relation, cache_dir, params_seed)
    _assert_valid_goal(s, params_seed)


def test_assets_are_well_formed(cache_dir):
    kinds = {k for tk, ak, _ in CASES.values() for k in (tk, ak)}
    for kind in sorted(kinds):
        a = build_asset(kind, cache_dir=cache_dir)
        assert a.collision and all(h.is_convex for h in a.collision), kind
        assert any(v.texture is not None for v in a.visual) or kind in ("test_tube",), kind
        assert 0.005 < a.mass < 6.0
        R = a.rest_rotation
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.isclose(np.linalg.det(R), 1.0)
    assert get_generator("test_tube").params_model().radius < get_generator("tube_rack").params_model().hole_radius


def test_params_outside_their_ranges_are_rejected(cache_dir):
    # Every in-range tube fits every in-range rack hole (radius 8.5 mm < 9.3 mm), so the
    # ranges themselves are what keeps pairs compatible: out-of-range values must not pass.
    with pytest.raises(AssetError, match="hole_radius"):
        build_asset("tube_rack", {"hole_radius": 0.02}, cache_dir=cache_dir)
    with pytest.raises(AssetError, match="body_radius"):
        build_asset("wine_bottle", {"body_radius": 0.06}, cache_dir=cache_dir)
    tube_hi = get_generator("test_tube").params_model.model_fields["radius"].metadata
    hole_lo = get_generator("tube_rack").params_model.model_fields["hole_radius"].metadata
    r_tube_max = max(getattr(m, "le", 0) or 0 for m in tube_hi)
    r_hole_min = min(getattr(m, "ge", 1) or 1 for m in hole_lo)
    assert r_tube_max < r_hole_min * np.cos(np.pi / 16)


def test_bottle_too_wide_for_cell_is_rejected(cache_dir):
    bottle = build_asset("wine_bottle", {"body_radius": 0.04}, cache_dir=cache_dir)
    rack = build_asset("wine_rack_2", {"cell_size": 0.095}, cache_dir=cache_dir)
    rel = get_relation("bottle_in_cell")
    # 80 mm bottle in a 95 mm cell is fine; shrink the annotation to make it not fit.
    rack.annotations.scalars["cell_size"] = 0.08
    with pytest.raises(AssetError, match="does not fit"):
        rel.sample_goal(bottle, rack, rel.place_anchor(rack), np.random.default_rng(0))
