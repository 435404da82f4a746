"""Escape MPC: a peg leaves a close-fitting socket without ever colliding."""

import numpy as np
import pytest
from pydantic import Field

from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.geometry.se3 import make_T
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.trajectory.escape import EscapeSettings, path_collision_free, plan_escape


class _Empty(AssetParams):
    pass


if "_escape_socket" not in registry():
    @register("_escape_socket", _Empty)
    def _socket(p) -> AssetDesign:
        # Four walls around a 3 cm square hole, 6 cm deep, on a base plate.
        w, h, t = 0.03, 0.06, 0.01
        parts = [P.box([0.07, 0.07, 0.01], center=(0, 0, 0.005))]
        for sx, sy, ex in [(1, 0, (t, w + 2 * t, h)), (-1, 0, (t, w + 2 * t, h)), (0, 1, (w, t, h)), (0, -1, (w, t, h))]:
            parts.append(P.box(ex, center=(sx * (w + t) / 2, sy * (w + t) / 2, 0.01 + h / 2)))
        return AssetDesign([VisualPart(m) for m in parts], [CollisionPart(m, convex=True) for m in parts], mass=1.0)

    @register("_escape_peg", _Empty)
    def _peg(p) -> AssetDesign:
        m = P.box([0.026, 0.026, 0.08], center=(0, 0, 0.04))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=0.1)


@pytest.fixture(scope="module")
def scene(cache_dir):
    layout = SceneLayout([
        SceneObject("anchor", build_asset("_escape_socket", {}, cache_dir), make_T(), fixed=True),
        SceneObject("target", build_asset("_escape_peg", {}, cache_dir), make_T(t=[0.3, 0, 0])),
    ])
    return compile_scene(layout)


def test_escape_path_is_collision_free_and_clears_the_anchor(scene):
    goal = make_T(t=[0.0, 0.0, 0.0105])  # peg standing in the socket, 2 mm play per side
    path = plan_escape(scene, "target", goal, settings=EscapeSettings(seed=1))
    assert path.ok, f"clearance {path.clearance:.3f} after {path.steps} steps"
    assert path_collision_free(scene, "target", path.poses)
    # Out of a socket the only way is up.
    assert path.poses[-1][2, 3] > goal[2, 3] + 0.06
    ins = path.insertion()
    np.testing.assert_allclose(ins[-1], goal)
    steps = np.linalg.norm(np.diff(path.poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.05


def test_running_out_of_steps_reports_failure(scene):
    # Three MPC steps cannot lift the peg 6 cm out of its socket.
    goal = make_T(t=[0.0, 0.0, 0.0105])
    path = plan_escape(scene, "target", goal, settings=EscapeSettings(max_steps=3))
    assert not path.ok and len(path.poses) <= 4
