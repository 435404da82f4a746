"""Goal trajectories, stage (d): from a validated goal to an executed arm trajectory.

The steps of the paper's "Trajectory generation": a kinematic escape path from
the goal (``escape``), reversed into an insertion reference; the forward MPC in
simulation warm-started by it (``insertion``), which checks that the object can
really be carried in and released into the relation (``goal_escape``); then the
xArm7 with its gripper picks the target at its start pose and carries it along the
insertion path (``grasp_pose``, ``pick_and_place`` with mink IK), timed by ruckig
(``timing``) and replayed in MuJoCo (``replay``), grasps and bases tried in turn
(``arm_attempts``).
"""

from __future__ import annotations

import time

import numpy as np

from ..sim.scene import SceneLayout
from .arm_attempts import GoalTrajectory, plan_arm_for_goal
from .goal_escape import escape_and_insert
from .goal_roll import rolled_goal, symmetric_goal_roll
from .goal_settings import GoalTrajectorySettings

_DEFAULT_SETTINGS = GoalTrajectorySettings()  # frozen: one instance serves every call


def plan_goal_trajectory(
    layout: SceneLayout, T_goal: np.ndarray, settings: GoalTrajectorySettings = _DEFAULT_SETTINGS,
    accept=None, target: str = "target", anchor: str = "anchor",
) -> GoalTrajectory:
    """Escape → insertion MPC → grasp → IK → ruckig → replay, for the target's validated goal ``T_goal``.

    Args:
        layout: the scene (target at its start pose).
        T_goal: ``(4, 4)`` validated goal pose.
        settings: knobs.
        accept: optional ``f(settled_T, touching) -> bool`` relation check for the forward MPC.
    """
    sec: dict[str, float] = {}
    t = time.perf_counter()
    esc, ins, esc_tries = escape_and_insert(layout, T_goal, settings, accept, target, anchor)
    sec["escape_insertion"] = time.perf_counter() - t
    path = esc.insertion()
    if not esc.ok:
        return GoalTrajectory(False, "escape", f"escape path did not clear the anchor "
                              f"(clearance {esc.clearance * 1000:.1f} mm after {esc.steps} steps)", path, seconds=sec,
                              tries=esc_tries)
    arm_part = plan_arm_trajectory(layout, T_goal, path, settings, target, anchor)
    arm_part.insertion_ok = bool(ins is not None and ins.ok)
    arm_part.seconds = {**sec, **arm_part.seconds}
    arm_part.tries = esc_tries + arm_part.tries
    return arm_part


def plan_arm_trajectory(
    layout: SceneLayout, T_goal: np.ndarray, path: np.ndarray,
    settings: GoalTrajectorySettings = _DEFAULT_SETTINGS, target: str = "target", anchor: str = "anchor",
) -> GoalTrajectory:
    """Grasp → IK → ruckig → replay of the xArm7 carrying the target along the insertion ``path``.

    Grasps (best first) and, for each, the base placements that reach both its start
    and goal TCP poses (``grasp_base_poses``) are tried in turn until a replay puts the
    object at the goal; an IK or replay failure moves on to the next base, then grasp.
    When all fail on a rotationally symmetric target whose up side at the start is turned
    away at the goal, the same is done for the goal and path turned about its symmetry
    axis (``settings.symmetric_roll``); the replay is then judged against that turned,
    physics-checked goal, which is the same placement of the same shape.

    Args:
        layout: the scene (target at its start pose).
        T_goal: ``(4, 4)`` validated goal pose.
        path: ``(K, 4, 4)`` object poses from free space into the goal.
        settings: knobs.

    Returns:
        A ``GoalTrajectory`` (``insertion_ok`` left False; the caller fills it).
    """
    res = plan_arm_for_goal(layout, T_goal, path, settings, target, anchor)
    if res.ok or not settings.symmetric_roll or res.failed_step not in ("grasp", "ik", "replay"):
        return res
    objs = {o.name: o for o in layout.objects}
    # Deliberate difference from the paper, whose replay must end within 1 cm / 5 deg of the validated goal:
    # for a target with a declared rotational symmetry the turn about that axis is not counted (as in the
    # symmetry-aware perception metrics), so the replay is judged against the turned, physics-checked goal.
    turn = symmetric_goal_roll(objs[target].asset, objs[target].T_wo, T_goal)
    if turn is None or abs(np.degrees(turn)) < settings.min_roll_deg:
        return res
    t = time.perf_counter()
    T_goal_r, path_r, why = rolled_goal(layout, T_goal, path, turn, target, settings.roll_settle,
                                        settings.replay.pos_tol, settings.replay.rot_tol_deg)
    try_ = {"step": "goal_roll", "roll_deg": round(float(np.degrees(turn)), 1), "reason": why}
    if why:
        res.tries.append(try_)
        return res
    res2 = plan_arm_for_goal(layout, T_goal_r, path_r, settings, target, anchor)
    res2.seconds["goal_roll"] = time.perf_counter() - t
    for k, v in res.seconds.items():
        res2.seconds[k] = res2.seconds.get(k, 0.0) + v
    res2.tries = res.tries + [try_] + res2.tries
    if not res2.ok:
        res2.reason = f"{res.reason}; with the goal turned {np.degrees(turn):.0f} deg about its symmetry axis: " \
            f"{res2.reason}"
    res2.goal_roll_deg = float(np.degrees(turn))
    return res2
