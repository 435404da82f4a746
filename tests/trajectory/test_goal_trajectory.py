"""Stage (d) end to end on a benchmark scene: the replayed xArm7 puts the tube in the rack."""

import numpy as np
import pytest

from imengine_core.assets.relations import get_relation
from imengine_core.manifest.scene_manifest import load_manifest
from imengine_core.physics.goal_validation import validate_goal
from imengine_core.sim.layout import scene_layout
from imengine_core.sim.scene import compile_scene
from imengine_core.trajectory.goal_trajectory import plan_goal_trajectory


@pytest.mark.slow
def test_tube_goal_trajectory_replays_into_the_rack():
    scene = load_manifest("assets/manifests/goal_benchmark.yaml").scene("tube-0")
    layout = scene_layout(scene)
    objs = {o.name: o for o in layout.objects}
    T = get_relation(scene.relation).sample_goal(objs["target"].asset, objs["anchor"].asset, objs["anchor"].T_wo,
                                                 np.random.default_rng(0))
    v = validate_goal(compile_scene(layout), "target", [T])
    assert v.ok
    r = plan_goal_trajectory(layout, v.T_validated)
    assert r.ok, f"{r.failed_step}: {r.reason}"
    assert r.replay.final_pos_err <= 0.01 and r.replay.final_rot_err_deg <= 5.0
    assert r.ik_collision_avoidance and r.replay.arm_penetration < 0.005


def _validated(scene_id):
    scene = load_manifest("assets/manifests/goal_benchmark.yaml").scene(scene_id)
    layout = scene_layout(scene)
    objs = {o.name: o for o in layout.objects}
    T = get_relation(scene.relation).sample_goal(objs["target"].asset, objs["anchor"].asset, objs["anchor"].T_wo,
                                                 np.random.default_rng(scene.seed))
    v = validate_goal(compile_scene(layout), "target", [T])
    assert v.ok
    return scene, layout, v.T_validated


@pytest.mark.slow
def test_mug_is_held_by_its_cup_and_hung_on_the_tree():
    from imengine_core.evaluation.relations import RelationState, check_relation

    scene, layout, T_goal = _validated("mug-0")
    r = plan_goal_trajectory(layout, T_goal)
    assert r.ok, f"{r.failed_step}: {r.reason}"
    objs = {o.name: o for o in layout.objects}
    rel = check_relation(scene.relation, objs["target"].asset, objs["anchor"].asset,
                         RelationState(r.replay.T_final, objs["anchor"].T_wo, r.replay.touching))
    assert rel.ok
    # The tries record the escape clearances searched and the grasp that worked, which was on the cup.
    assert any("clearance_mm" in t for t in r.tries)
    arm_tries = [t for t in r.tries if t.get("step") in ("replay", "replan")]
    assert arm_tries and arm_tries[-1]["part"] == "cup_rim"


def test_held_gripper_path_keeps_object_and_gripper_clear(cache_dir):
    from imengine_core.assets.registry import build_asset
    from imengine_core.geometry.se3 import make_T, rot_x
    from imengine_core.sim.scene import SceneLayout, SceneObject
    from imengine_core.trajectory.escape import (
        path_collision_free,
        scene_with_held_gripper,
    )
    from imengine_core.trajectory.goal_escape import held_gripper_path
    from imengine_core.trajectory.grasp_pose import GripperProxy
    from tests.trajectory.peg_socket import GOAL, PEG, SOCKET

    layout = SceneLayout([
        SceneObject("anchor", build_asset(SOCKET, {}, cache_dir), make_T(), fixed=True),
        SceneObject("target", build_asset(PEG, {}, cache_dir), make_T(t=[0.3, 0, 0])),
    ])
    # Grasped from above by the peg's top, the pads 6 mm above the socket's rim at the goal.
    T_og = make_T(rot_x(np.pi), [0.0, 0.0, 0.085])
    opening = 0.046
    path = held_gripper_path(layout, GOAL, T_og, opening)
    assert path is not None
    np.testing.assert_allclose(path[-1], GOAL)
    pr = GripperProxy()
    held = scene_with_held_gripper(layout, T_og, pr.boxes(opening), "target",
                                   (pr.wrist_radius, pr.wrist_length / 2,
                                    pr.palm_z - pr.palm_half[2] - pr.wrist_length / 2))
    assert path_collision_free(held, "target", path)
    # Out of a socket the only way is up.
    assert path[0][2, 3] > GOAL[2, 3] + 0.06


def test_up_face_towards_wall_flags_goals_that_need_the_object_turned_over():
    from imengine_core.assets.fixtures import Wall
    from imengine_core.geometry.se3 import make_T, rot_y
    from imengine_core.sim.scene import SceneLayout
    from imengine_core.trajectory.grasp_at_goal import up_face_towards_wall

    walled, open_ = SceneLayout([], wall=Wall(x=-0.3)), SceneLayout([])
    T_start = make_T(t=[0.1, 0.2, 0.0])  # lying flat, object z up
    towards = make_T(rot_y(-np.pi / 2), [-0.25, 0.0, 0.3])  # object z -> world -x: up side to the wall
    away = make_T(rot_y(np.pi / 2), [-0.25, 0.0, 0.3])  # object z -> world +x: up side to the camera
    np.testing.assert_allclose(towards[:3, 2], [-1, 0, 0], atol=1e-9)
    assert up_face_towards_wall(walled, T_start, towards)
    assert not up_face_towards_wall(walled, T_start, away)
    assert not up_face_towards_wall(open_, T_start, towards)


def test_path_anchor_clearance_sees_the_gripper_pass_through_the_anchor(cache_dir):
    from imengine_core.assets.registry import build_asset
    from imengine_core.geometry.se3 import make_T
    from imengine_core.trajectory.grasp_pose import GripperProxy, path_anchor_clearance
    from tests.trajectory.peg_socket import SOCKET

    socket = build_asset(SOCKET, {}, cache_dir)
    T_og = make_T(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.06])  # from above, TCP 6 cm up the peg
    opening = 0.04  # pads 20-30 mm either side of the peg's axis, over the socket's walls (15-25 mm)
    assert opening < GripperProxy().stroke
    high = np.stack([make_T(t=[0.0, 0.0, z]) for z in np.linspace(0.3, 0.2, 5)])
    assert path_anchor_clearance(T_og, opening, high, socket, make_T()) == pytest.approx(0.03)  # capped
    # Down to the peg resting in the socket: the pads' tips end 2 cm deep in its walls.
    down = np.stack([make_T(t=[0.0, 0.0, z]) for z in np.linspace(0.3, 0.0105, 20)])
    assert path_anchor_clearance(T_og, opening, down, socket, make_T()) < -0.002
    # Wide open (85 mm) they pass outside the walls.
    assert path_anchor_clearance(T_og, GripperProxy().stroke, down, socket, make_T()) > 0.01


def test_symmetric_goal_roll_puts_the_start_up_side_up_at_the_goal(cache_dir):
    from imengine_core.assets.goal.rel_bottle_on_rack import lying_rotation
    from imengine_core.assets.registry import build_asset
    from imengine_core.geometry.se3 import make_T, rot_axis_angle
    from imengine_core.trajectory.goal_roll import symmetric_goal_roll
    from tests.trajectory.peg_socket import SOCKET

    bottle = build_asset("wine_bottle", {}, cache_dir)
    up = np.array([0.0, 0.0, 1.0])
    T_start = make_T(lying_rotation(bottle, [1.0, 0.0, 0.0], 0), [0.2, 0.1, 0.037])
    for steps in (16, 8, 5, 0):  # goal rolled 180, 90, 56 and 0 deg about the bottle's axis, along y
        T_goal = make_T(lying_rotation(bottle, [0.0, 1.0, 0.0], steps), [0.0, -0.1, 0.2])
        turn = symmetric_goal_roll(bottle, T_start, T_goal)
        assert abs(abs(turn) - 2 * np.pi * steps / 32) < 1e-6
        R = T_goal[:3, :3] @ rot_axis_angle(bottle.annotations.axes["symmetry_axis"], turn)
        np.testing.assert_allclose(R.T @ up, T_start[:3, :3].T @ up, atol=1e-9)
        # The turn is about the axis: the axis itself stays where the goal put it.
        np.testing.assert_allclose(R @ bottle.annotations.axes["bottle_axis"],
                                   T_goal[:3, :3] @ bottle.annotations.axes["bottle_axis"], atol=1e-9)
    # Standing upright, the roll does not change which side is up; no symmetry axis, no turn.
    assert symmetric_goal_roll(bottle, T_start, make_T(t=[0.0, 0.0, 0.2])) is None
    assert symmetric_goal_roll(build_asset(SOCKET, {}, cache_dir), T_start, T_start) is None


def test_rolled_goal_is_checked_in_physics():
    from imengine_core.geometry.se3 import make_T, pose_error
    from imengine_core.trajectory.goal_roll import rolled_goal

    scene = load_manifest("assets/manifests/goal_benchmark.yaml").scene("wine1-0")
    layout = scene_layout(scene)
    T_rest = {o.name: o for o in layout.objects}["target"].T_wo  # lying on the table
    path = np.stack([make_T(t=[0.0, 0.0, z]) @ T_rest for z in (0.1, 0.05, 0.0)])
    T_r, path_r, why = rolled_goal(layout, T_rest, path, np.pi, seconds=1.0)
    assert why == ""
    dt, dr = pose_error(T_r, T_rest)
    assert dt < 0.002 and abs(dr - 180.0) < 2.0  # the same place, turned over about the axis
    np.testing.assert_allclose(path_r[-1], T_r)
    assert pose_error(path_r[0], path[0])[0] < 1e-9  # the origin lies on the axis: positions unchanged
    # 5 cm above the table the turned goal falls: rejected with the drift as the reason.
    lifted = make_T(t=[0.0, 0.0, 0.05]) @ T_rest
    _, _, why = rolled_goal(layout, lifted, path, np.pi, seconds=1.0)
    assert "drifts" in why


@pytest.mark.slow
def test_wine_bottle_goal_turned_about_its_axis_is_reached_from_above():
    """wine1-0: the goal lies rolled 180 deg from the start, so every grasp from above reaches it from below,
    through the rails; planned for the turned goal, the neck is held from above and the replay lands it."""
    from imengine_core.evaluation.relations import RelationState, check_relation
    from imengine_core.trajectory.goal_escape import escape_and_insert
    from imengine_core.trajectory.goal_settings import GoalTrajectorySettings
    from imengine_core.trajectory.goal_trajectory import plan_arm_trajectory

    scene, layout, T_goal = _validated("wine1-0")
    esc, _, _ = escape_and_insert(layout, T_goal)
    r = plan_arm_trajectory(layout, T_goal, esc.insertion())
    assert r.ok, f"{r.failed_step}: {r.reason}"
    assert abs(abs(r.goal_roll_deg) - 180.0) < 1.0
    assert r.replay.arm_penetration < 0.005
    objs = {o.name: o for o in layout.objects}
    assert check_relation(scene.relation, objs["target"].asset, objs["anchor"].asset,
                          RelationState(r.replay.T_final, objs["anchor"].T_wo, r.replay.touching)).ok
    # Without the turn, no grasp gets there.
    r0 = plan_arm_trajectory(layout, T_goal, esc.insertion(), GoalTrajectorySettings(symmetric_roll=False))
    assert not r0.ok


def test_up_face_towards_sees_the_start_up_side_face_the_anchor(cache_dir):
    from imengine_core.assets.registry import build_asset
    from imengine_core.geometry.se3 import make_T, rot_y
    from imengine_core.sim.scene import SceneLayout, SceneObject
    from imengine_core.trajectory.grasp_at_goal import up_face_towards
    from tests.trajectory.peg_socket import PEG, SOCKET

    # The socket 12 cm behind (-x) the goal; the peg lying at the start with its object z up.
    layout = SceneLayout([
        SceneObject("anchor", build_asset(SOCKET, {}, cache_dir), make_T(t=[-0.12, 0.0, 0.0]), fixed=True),
        SceneObject("target", build_asset(PEG, {}, cache_dir), make_T(t=[0.3, 0.0, 0.0])),
    ])
    T_start = make_T(t=[0.3, 0.0, 0.0])
    towards = make_T(rot_y(-np.pi / 2), [0.0, 0.0, 0.04])  # object z -> world -x, at the socket
    away = make_T(rot_y(np.pi / 2), [0.0, 0.0, 0.04])
    assert up_face_towards(layout, T_start, towards)
    assert not up_face_towards(layout, T_start, away)
    assert not up_face_towards(layout, T_start, T_start)  # up is still up: nothing above
    # Farther than the gripper reaches, the anchor is not in the way (its nearest point is 4.5 cm off), and a
    # narrow gripper passes beside it.
    assert not up_face_towards(layout, T_start, towards, reach=0.04)
    assert up_face_towards(layout, T_start, make_T(t=[0.0, 0.08, 0.0]) @ towards)
    assert not up_face_towards(layout, T_start, make_T(t=[0.0, 0.08, 0.0]) @ towards, radius=0.02)


@pytest.mark.slow
def test_flipped_scissors_fail_early_with_the_regrasp_reason():
    """scissor-0: every grasp from above holds the loops on the side that faces the post at the goal."""
    from imengine_core.trajectory.goal_escape import escape_and_insert
    from imengine_core.trajectory.goal_trajectory import plan_arm_trajectory

    _, layout, T_goal = _validated("scissor-0")
    esc, _, _ = escape_and_insert(layout, T_goal)
    r = plan_arm_trajectory(layout, T_goal, esc.insertion())
    assert not r.ok and r.failed_step == "grasp"
    assert "regrasp" in r.reason and "through the anchor" in r.reason
    assert [t["step"] for t in r.tries] == ["hopeless"]
    assert r.seconds["ik"] == 0.0 and r.seconds["replay"] == 0.0
