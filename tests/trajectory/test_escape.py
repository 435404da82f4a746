"""Escape MPC: a peg leaves a close-fitting socket without ever colliding."""

import numpy as np
import pytest

from imengine_core.assets.registry import build_asset
from imengine_core.geometry.se3 import make_T
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.trajectory.escape import (
    EscapeSettings,
    path_collision_free,
    plan_escape,
)
from tests.trajectory.peg_socket import PEG, SOCKET


@pytest.fixture(scope="module")
def scene(cache_dir):
    layout = SceneLayout([
        SceneObject("anchor", build_asset(SOCKET, {}, cache_dir), make_T(), fixed=True),
        SceneObject("target", build_asset(PEG, {}, cache_dir), make_T(t=[0.3, 0, 0])),
    ])
    return compile_scene(layout)


def test_escape_path_is_collision_free_and_clears_the_anchor(scene):
    goal = make_T(t=[0.0, 0.0, 0.0105])  # peg standing in the socket, 2 mm play per side
    path = plan_escape(scene, "target", goal, settings=EscapeSettings(seed=1))
    assert path.ok, f"clearance {path.clearance:.3f} after {path.steps} steps"
    assert path_collision_free(scene, "target", path.poses)
    # ... and so is the motion between the poses (checked 3 mm / 3 deg apart).
    assert path_collision_free(scene, "target", path.poses, max_step=0.003)
    # Out of a socket the only way is up.
    assert path.poses[-1][2, 3] > goal[2, 3] + 0.06
    ins = path.insertion()
    np.testing.assert_allclose(ins[-1], goal)
    steps = np.linalg.norm(np.diff(path.poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.05


def test_a_jump_through_a_wall_is_a_collision_of_the_motion_not_of_its_ends(scene):
    # From the socket 4 cm sideways at the same height: both poses are free, the peg passes through the
    # socket's 10 mm +x wall in between.
    goal = make_T(t=[0.0, 0.0, 0.0105])
    jump = np.stack([goal, make_T(t=[0.04, 0.0, 0.0105])])
    assert path_collision_free(scene, "target", jump)
    assert not path_collision_free(scene, "target", jump, max_step=0.003)


def test_escape_actions_are_checked_along_their_motion(scene):
    # Actions up to 4 cm (step std 1 cm) could jump over the 10 mm wall if only their end poses were checked.
    goal = make_T(t=[0.0, 0.0, 0.0105])
    st = EscapeSettings(seed=0, step_translation=0.01, max_check_step=0.003)
    path = plan_escape(scene, "target", goal, settings=st)
    assert path.ok
    assert path_collision_free(scene, "target", path.poses, max_step=0.003)
    assert path.poses[-1][2, 3] > goal[2, 3] + 0.06


def test_running_out_of_steps_reports_failure(scene):
    # Three MPC steps cannot lift the peg 6 cm out of its socket.
    goal = make_T(t=[0.0, 0.0, 0.0105])
    path = plan_escape(scene, "target", goal, settings=EscapeSettings(max_steps=3))
    assert not path.ok and len(path.poses) <= 4


def test_escape_path_keeps_its_clearance_once_it_has_it(scene):
    from imengine_core.trajectory.escape import _KinematicChecker

    goal = make_T(t=[0.0, 0.0, 0.0105])
    st = EscapeSettings(seed=1, path_clearance=0.002)
    path = plan_escape(scene, "target", goal, settings=st)
    assert path.ok
    chk = _KinematicChecker(scene, "target", "anchor", st.max_penetration, st.path_clearance)
    d = np.array([chk.min_distance(T) for T in path.poses])
    assert d[0] < st.path_clearance  # the goal rests on the socket's floor
    # The gap never closes: each pose is at least as far as min(clearance, the previous pose's gap).
    assert np.all(d[1:] >= np.minimum(st.path_clearance, d[:-1]) - 2e-4)
    assert d[-1] >= st.path_clearance - 1e-9


def test_escape_with_a_held_gripper_keeps_the_gripper_clear(cache_dir):
    from imengine_core.trajectory.escape import scene_with_held_gripper

    layout = SceneLayout([
        SceneObject("anchor", build_asset(SOCKET, {}, cache_dir), make_T(), fixed=True),
        SceneObject("target", build_asset(PEG, {}, cache_dir), make_T(t=[0.3, 0, 0])),
    ])
    plain = compile_scene(layout)
    # A "finger" held 5 mm outside the socket's base plate, reaching 5 mm below the peg's base.
    finger = np.array([[[0.045, 0.0, 0.025], [0.005, 0.01, 0.03]]])
    held = scene_with_held_gripper(layout, make_T(), finger)
    tid = held.object_ids["target"]
    assert np.sum(held.geom_object_id == tid) == np.sum(plain.geom_object_id == tid) + 1
    goal = make_T(t=[0.0, 0.0, 0.0105])
    assert path_collision_free(held, "target", goal[None])
    # Lifted clear of the socket and moved 2 cm towards -x: the peg is free, the finger is in the +x wall.
    T = make_T(t=[-0.02, 0.0, 0.0105 + 0.061])
    assert path_collision_free(plain, "target", T[None])
    assert not path_collision_free(held, "target", T[None])
    path = plan_escape(held, "target", goal, settings=EscapeSettings(seed=1))
    assert path.ok
    assert path_collision_free(held, "target", path.poses)
