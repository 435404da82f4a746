"""Forward insertion MPC: a carried peg is inserted into a close-fitting socket in simulation."""

import numpy as np
import pytest

from imengine_core.assets.registry import build_asset
from imengine_core.errors import SimulationError
from imengine_core.geometry.se3 import make_T, pose_error
from imengine_core.sim.scene import SceneLayout, SceneObject
from imengine_core.trajectory.escape import EscapeSettings, plan_escape
from imengine_core.trajectory.insertion import (
    GRASP_BODY,
    InsertionSettings,
    build_insertion,
    resample_path,
    solve_insertion,
    straight_reference,
)
from tests.trajectory.peg_socket import GOAL, PEG, SOCKET


@pytest.fixture(scope="module")
def layout(cache_dir):
    return SceneLayout([
        SceneObject("anchor", build_asset(SOCKET, {}, cache_dir), make_T(), fixed=True),
        SceneObject("target", build_asset(PEG, {}, cache_dir), make_T(t=[0.3, 0, 0])),
    ])


@pytest.fixture(scope="module")
def escape(layout):
    from imengine_core.sim.scene import compile_scene

    path = plan_escape(compile_scene(layout), "target", GOAL, settings=EscapeSettings(seed=1))
    assert path.ok
    return path


def test_resample_path_bounds_steps_and_keeps_ends():
    a, b = make_T(t=[0, 0, 0]), make_T(t=[0.1, 0, 0])
    out = resample_path(np.stack([a, b]), 0.004, 3.0)
    np.testing.assert_allclose(out[0], a)
    np.testing.assert_allclose(out[-1], b)
    assert np.linalg.norm(np.diff(out[:, :3, 3], axis=0), axis=1).max() <= 0.004 + 1e-9


def test_grasp_holds_the_object_against_gravity(layout, escape):
    prob = build_insertion(layout, GOAL, escape.insertion(), settings=InsertionSettings(max_extra_steps=0))
    sc = prob.scene
    assert sc.model.body_mocapid[sc.body_id(GRASP_BODY)] >= 0
    import mujoco

    mujoco.mj_resetData(sc.model, sc.data)
    for _ in range(500):  # 1 s held still in free space
        mujoco.mj_step(sc.model, sc.data)
    dt, _ = pose_error(sc.object_pose("target"), prob.reference[0])
    assert dt < 0.003


def test_warm_started_insertion_succeeds(layout, escape):
    prob = build_insertion(layout, GOAL, escape.insertion())
    res = solve_insertion(prob, accept=lambda T, touch: "anchor" in touch)
    assert res.ok, res.reason
    assert res.reached and res.settled_near_goal and res.accepted
    assert res.translation_error < 0.01 and res.rotation_error < 5.0
    assert len(res.poses) == res.steps + 1
    # The carried peg went down through the opening, not through the walls.
    assert res.poses[0][2, 3] > GOAL[2, 3] + 0.05


def test_straight_reference_from_the_side_is_blocked(layout, escape):
    # Without the escape path, a start beside the socket at goal height drives the peg
    # into the socket wall: the forward search does not find the way over it.
    start = make_T(t=[0.12, 0.0, 0.0105])
    prob = build_insertion(layout, GOAL, straight_reference(start, GOAL), warm_start=False,
                           settings=InsertionSettings(max_extra_steps=20))
    res = solve_insertion(prob)
    assert not res.ok and not res.reached
    assert "did not reach" in res.reason


def test_accept_check_is_part_of_success(layout, escape):
    prob = build_insertion(layout, GOAL, escape.insertion())
    res = solve_insertion(prob, accept=lambda T, touch: False)
    assert res.reached and res.settled_near_goal
    assert res.accepted is False and not res.ok


def test_bad_reference_is_rejected(layout):
    with pytest.raises(SimulationError, match="reference"):
        build_insertion(layout, GOAL, GOAL[None])
