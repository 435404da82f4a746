"""Goal trajectories, stage (d): from a validated goal to an executed arm trajectory.

The steps of the paper's "Trajectory generation": a kinematic escape path from
the goal (``escape``), reversed into an insertion reference; the forward MPC in
simulation warm-started by it (``insertion``), which checks that the object can
really be carried in and released into the relation; then the xArm7 with its
gripper picks the target at its start pose and carries it along the insertion
path (``grasp_pose``, ``arm`` with mink IK), timed by ruckig (``timing``) and
replayed in MuJoCo (``replay``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import trimesh

from ..assets.asset import Asset
from ..geometry.se3 import (
    R_from_quat_wxyz,
    inv_T,
    make_T,
    rot_axis_angle,
    transform_points,
)
from ..sim.scene import SceneLayout, compile_scene
from ..sim.settle import settle
from .arm import (
    PHASES,
    ArmPlan,
    PlanSettings,
    build_arm_scene,
    grasp_base_poses,
    plan_pick_and_place,
    pose_errors,
    start_posture,
)
from .escape import EscapeSettings, plan_escape, scene_with_held_gripper
from .grasp_pose import GripperProxy, path_anchor_clearance, sample_grasps
from .insertion import InsertionSettings, insert
from .replay import ReplayResult, ReplaySettings, replay
from ..robots.xarm7 import load_xarm7
from .timing import time_parameterize


@dataclass(frozen=True)
class GoalTrajectorySettings:
    """Knobs of stage (d).

    Attributes:
        escape: escape MPC settings.
        insertion: forward MPC settings.
        plan: pick-and-place geometry and IK.
        replay: replay settings.
        speed: fraction of the arm's velocity and acceleration limits used.
        grasp_dwell: time the arm waits while the gripper closes or opens [s].
        settle_dwell: time the arm waits at the grasp (and at the goal) before the gripper closes (opens)
            [s]: the position servos still lag a few mm on arrival, and jaws closing then shove the object
            that far in the hand (3.5 mm on mug-0), enough to miss a branch at the goal.
        dt: trajectory sampling period [s].
        max_grasps: grasp candidates tried, best first.
        max_bases: base placements tried per grasp (``grasp_base_poses`` order).
        spare_bases: further placements that stand in for those whose home posture collides.
        ik_without_collision_avoidance: when the IK with the collision limit fails for a grasp, plan
            it again without the limit and let the replay judge.
        escape_clearances: escape path clearances tried in turn (``escape_and_insert``) [m].
        escape_seeds: escape sampling seeds tried in turn, each with every clearance.
        replan_in_hand: when a replay fails after a grasp, re-plan the carry, insertion and release for the
            in-hand pose measured after the lift (``in_hand_pose``) and replay again.
        replan_pos_tol: re-plan only when the in-hand pose differs from the planned grasp by more than
            this [m] ...
        replan_rot_tol_deg: ... or this [deg].
        held_gripper_escape: when the collision-avoiding IK cannot follow the insertion path with a grasp,
            plan the escape again with that grasp's gripper held on the object (``held_gripper_path``) and
            follow that path instead.
        held_direction_weight: reward per metre that path moves away from the anchor (``EscapeSettings.w_direction``).
        escape_directions: world directions (unit vectors) the escape is drawn towards, each at every clearance
            with the first seed, when no undirected try clears the anchor. A loop threaded on a bar must leave
            by the bar's free end: once the escape checks the motion between its poses (no more jumping
            through the 9 mm bar), the undirected search pushed scissor-1's loop against the post for all
            250 steps, whereas drawn along the bar it leaves in 23.
        escape_direction_weight: reward per metre along such a direction (``EscapeSettings.w_direction``).
        hopeless_path_depth: when the gripper proxy of every grasp gets deeper than this [m] into the anchor
            along the object's insertion path (``path_anchor_clearance``) and no path of object and gripper
            together (``held_gripper_path``) exists for the least deep one, the arm plan fails at once (step
            ``grasp``) instead of trying every grasp and base; ``None`` turns the check off. On the goal
            benchmark the flipped scissors' grasps are 11.4-12.3 mm deep, while scenes that succeed reach at
            most 7.2 mm (wine2-3, bottle in a cell) with their least deep grasp.
        symmetric_roll: for a target with a rotational symmetry axis (annotations ``symmetry_axis``), when the
            arm fails on the validated goal, plan again for the goal turned about that axis so that the side
            that is up at the start is up at the goal (``symmetric_goal_roll``, checked by ``rolled_goal``).
        min_roll_deg: ... only when that turn is at least this large [deg].
        roll_settle: simulated time the turned goal must rest within the replay's tolerances [s].
    """

    escape: EscapeSettings = field(default_factory=EscapeSettings)
    insertion: InsertionSettings = field(default_factory=InsertionSettings)
    plan: PlanSettings = field(default_factory=PlanSettings)
    replay: ReplaySettings = field(default_factory=ReplaySettings)
    speed: float = 0.5
    grasp_dwell: float = 0.6
    settle_dwell: float = 0.4
    dt: float = 0.02
    max_grasps: int = 6
    max_bases: int = 2
    spare_bases: int = 4
    ik_without_collision_avoidance: bool = True
    replan_in_hand: bool = True
    escape_clearances: tuple = (0.002, 0.0)
    escape_seeds: tuple = (0, 1)
    replan_pos_tol: float = 0.001
    replan_rot_tol_deg: float = 1.0
    held_gripper_escape: bool = True
    held_direction_weight: float = 1.0
    escape_directions: tuple = ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0))
    escape_direction_weight: float = 1.0
    hopeless_path_depth: float | None = 0.01
    symmetric_roll: bool = True
    min_roll_deg: float = 30.0
    roll_settle: float = 2.0


@dataclass
class GoalTrajectory:
    """Outcome of stage (d).

    Attributes:
        ok: the replayed arm trajectory put the object at the goal.
        failed_step: ``escape``, ``insertion``, ``grasp``, ``ik`` or ``replay`` when not ok.
        reason: why not.
        insertion_path: ``(K, 4, 4)`` reversed escape path (object poses into the goal).
        insertion_ok: the warm-started forward MPC carried the object in and it settled.
        replay: the replayed trajectory (arrays for the episode), when IK succeeded.
        seconds: wall time per step [s].
        ik_collision_avoidance: the successful plan was solved with the arm-environment collision
            limit (False: it needed the fallback without it; ``replay.arm_penetration`` says how deep
            the arm then touched the table, wall or anchor).
        tries: one dict per escape / grasp / base / replay try (diagnostics).
        goal_roll_deg: turn about the target's symmetry axis of the goal the arm was planned for (0: the
            validated goal itself; ``symmetric_goal_roll``).
        T_goal: ``(4, 4)`` the goal the replay was judged against (the validated goal, or its turned twin).
    """

    ok: bool
    failed_step: str
    reason: str
    insertion_path: np.ndarray
    insertion_ok: bool = False
    replay: ReplayResult | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    ik_collision_avoidance: bool = True
    tries: list = field(default_factory=list)
    goal_roll_deg: float = 0.0
    T_goal: np.ndarray | None = None


def symmetric_goal_roll(target: Asset, T_start: np.ndarray, T_goal: np.ndarray, min_perp: float = 0.3) -> float | None:
    """Turn [rad] about the target's symmetry axis that, applied to ``T_goal`` (``T_goal @ R_axis(turn)``), puts
    the side of the target that faces up at ``T_start`` up at the goal too; ``None`` without a symmetry axis
    (annotations ``axes['symmetry_axis']``, through the object origin) or when the axis is near vertical at
    either pose (``min_perp``: smallest horizontal part of the up direction, object frame).

    A rotationally symmetric target occupies the same space at every such turn of its goal, and the goal
    relation does not depend on it; only a label shows the turn in the image (the bottle's six stripes,
    modulo 60 deg), and the validated goal's roll comes from the hypothesis it started from (the
    benchmark's bottles lie at a random roll). A parallel-jaw grasp on a lying bottle or tube can only come
    from above, so with the goal rolled by 180 deg the jaws would reach it from below, through the rack's
    rails (wine1-0); with the up sides matched the same grasp comes from above at the goal. With a discrete
    symmetry (``scalars['symmetry_order']`` n > 0) the turn is rounded to a multiple of 2 pi / n.
    """
    ann = target.annotations
    if "symmetry_axis" not in ann.axes:
        return None
    a = np.asarray(ann.axes["symmetry_axis"], float)
    a = a / np.linalg.norm(a)
    up = np.array([0.0, 0.0, 1.0])
    u_s, u_g = T_start[:3, :3].T @ up, T_goal[:3, :3].T @ up
    u_s, u_g = u_s - (u_s @ a) * a, u_g - (u_g @ a) * a
    if min(np.linalg.norm(u_s), np.linalg.norm(u_g)) < min_perp:
        return None
    # R_axis(turn) maps u_s onto u_g, so that (T_goal @ R_axis(turn))^T up = u_s.
    turn = float(np.arctan2(np.cross(u_s, u_g) @ a, u_s @ u_g))
    order = int(ann.scalars.get("symmetry_order", 0))
    if order > 0:
        step = 2 * np.pi / order
        turn = float(np.round(turn / step) * step)
    return turn


def rolled_goal(
    layout: SceneLayout, T_goal: np.ndarray, path: np.ndarray, turn: float, target: str = "target",
    seconds: float = 2.0, pos_tol: float = 0.01, rot_tol_deg: float = 5.0, max_penetration: float = 0.001,
) -> tuple[np.ndarray, np.ndarray, str]:
    """The goal and insertion path turned by ``turn`` [rad] about the target's symmetry axis, with the turned
    goal checked in physics (``settle``: it must start at most ``max_penetration`` [m] inside anything and
    drift under ``pos_tol`` [m] / ``rot_tol_deg`` [deg] in ``seconds`` [s]; its collision hulls need not be
    exactly symmetric).

    Returns:
        ``(T_goal_turned (4, 4), path_turned (K, 4, 4), reason)``; the goal is the settled pose and ends the
        path; ``reason`` is empty when the check passed.
    """
    objs = {o.name: o for o in layout.objects}
    a = np.asarray(objs[target].asset.annotations.axes["symmetry_axis"], float)
    T_r = make_T(rot_axis_angle(a, turn))
    res = settle(compile_scene(layout), target, T_goal @ T_r, seconds)
    path_r = np.stack([T @ T_r for T in np.asarray(path, float)])
    path_r[-1] = res.T_end
    why = ""
    if res.initial_penetration > max_penetration:
        why = f"turned goal starts {res.initial_penetration * 1e3:.1f} mm in collision"
    elif res.translation_drift > pos_tol or res.rotation_drift > rot_tol_deg:
        why = f"turned goal drifts {res.translation_drift * 1e3:.1f} mm / {res.rotation_drift:.1f} deg"
    return res.T_end, path_r, why


def in_hand_pose(rep: ReplayResult, traj, plan: ArmPlan) -> np.ndarray:
    """``(4, 4)`` TCP in the object frame measured in the replay at the end of the plan's lift."""
    k_end = int(np.flatnonzero(plan.phase <= PHASES.index("lift"))[-1])
    k = min(int(np.searchsorted(rep.t, traj.waypoint_times[k_end] - 1e-9)), len(rep.t) - 1)

    def T7(p):
        return make_T(R_from_quat_wxyz(p[3:]), p[:3])

    return inv_T(T7(rep.object_pose[k])) @ T7(rep.ee_pose[k])


def plan_dwell(plan: ArmPlan, settings: GoalTrajectorySettings) -> np.ndarray:
    """``(N,)`` dwell per waypoint [s]: ``grasp_dwell`` while the gripper closes or opens, ``settle_dwell``
    at the waypoint before each (same configuration, gripper unchanged) so the arm settles first."""
    dwell = np.zeros(len(plan.q))
    for i in (plan.grasp_index, plan.release_index):
        if i >= 0:
            dwell[i] = settings.grasp_dwell
            if i > 0:
                dwell[i - 1] = settings.settle_dwell
    return dwell


def escape_and_insert(
    layout: SceneLayout, T_goal: np.ndarray, settings: GoalTrajectorySettings = GoalTrajectorySettings(),
    accept=None, target: str = "target", anchor: str = "anchor",
):
    """Escape paths at the clearances ``settings.escape_clearances`` (for each of ``settings.escape_seeds``) in
    turn, each checked by the warm-started forward insertion MPC; the first that the MPC carries into the goal
    is kept (else the first collision-free one: both searches are sampling-based, so restarts help).

    A path that keeps a few mm from the anchor is what lets a mug's handle thread onto its branch in
    simulation (mug-0: the grazing path jammed 2 cm short, 2 mm clearance went in); a bottle sliding into a
    tight cell needs the grazing one, so both are tried.

    Returns:
        ``(EscapePath, InsertionResult, tries)``, ``tries`` listing ``{clearance_mm, escape_ok, insertion_ok,
        reason}`` per clearance tried.
    """
    tries = []
    first = None
    scene = compile_scene(layout)
    undirected = [(seed, c, None) for seed in settings.escape_seeds for c in settings.escape_clearances]
    directed = [(settings.escape_seeds[0], c, tuple(u)) for u in settings.escape_directions
                for c in settings.escape_clearances]
    for k, (seed, c, u) in enumerate(undirected + directed):
        if k == len(undirected) and first is not None and first[1] is not None:
            break  # an undirected path cleared the anchor: the directed ones are only for when none did
        extra = {} if u is None else {"direction": u, "w_direction": settings.escape_direction_weight}
        esc = plan_escape(scene, target, T_goal, anchor, replace(settings.escape, path_clearance=c, seed=seed, **extra))
        try_ = {"clearance_mm": c * 1e3, "seed": seed, "direction": u, "escape_ok": bool(esc.ok)}
        if not esc.ok:
            tries.append({**try_, "insertion_ok": False,
                          "reason": f"escape clearance {esc.clearance * 1e3:.1f} mm after {esc.steps} steps"})
            first = first or (esc, None)
            continue
        ins = insert(layout, T_goal, esc.insertion(), target, settings.insertion, accept=accept)
        tries.append({**try_, "insertion_ok": bool(ins.ok), "reason": ins.reason})
        if ins.ok:
            return esc, ins, tries
        if first is None or first[1] is None:
            first = (esc, ins)
    return first[0], first[1], tries


def gripper_clear_of_wall(layout: SceneLayout, T_wg: np.ndarray, opening: float, margin: float = 0.002,
                          proxy: GripperProxy | None = None) -> bool:
    """Whether the gripper proxy (jaws ``opening`` [m] apart) at TCP pose ``T_wg`` stays ``margin`` [m] in
    front of the scene's wall (always, without a wall).

    ``sample_grasps`` checks the proxy against the table and the anchor but not the wall, so on the hanger
    scenes most of its grasps hold the wire from behind, the palm and wrist inside the wall at the goal.
    """
    if layout.wall is None:
        return True
    proxy = proxy or GripperProxy()
    return bool(transform_points(T_wg, proxy.points(opening))[:, 0].min() >= layout.wall.x + margin)


def up_face_towards_wall(layout: SceneLayout, T_start: np.ndarray, T_goal: np.ndarray, cos_min: float = 0.7) -> bool:
    """Whether the object's side that faces up at ``T_start`` faces the wall (-x) at ``T_goal``.

    Then a grasp from above at the start (the only kind a flat object lying on the table allows) has the
    gripper behind the object at the goal, inside the wall (hanger-2, hanger-3): only a regrasp that turns
    the object over would reach that goal.
    """
    if layout.wall is None:
        return False
    up_goal = T_goal[:3, :3] @ T_start[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return bool(-up_goal[0] >= cos_min)


def up_face_towards(layout: SceneLayout, T_start: np.ndarray, T_goal: np.ndarray, target: str = "target",
                    anchor: str = "anchor", reach: float = 0.25, radius: float = 0.06) -> bool:
    """Whether the object's side that faces up at ``T_start`` faces the anchor or the wall at ``T_goal``: part
    of the anchor's surface lies in the cylinder of ``radius`` [m] (about the palm's half width) that runs
    ``reach`` [m] (about the gripper's length from the TCP to the wrist's end) from the target's centre at
    the goal along that side's normal, or ``up_face_towards_wall``.

    A grasp from above at the start then has the gripper between the object and the anchor at the goal
    (scissor-0: the loops face the bar's post, 6 cm away).
    """
    if up_face_towards_wall(layout, T_start, T_goal):
        return True
    objs = {o.name: o for o in layout.objects}
    if anchor not in objs:
        return False
    u = T_goal[:3, :3] @ T_start[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    tgt, anc = objs[target], objs[anchor]
    c = transform_points(T_goal, tgt.asset.mesh.bounds.mean(axis=0)[None])[0]
    pts, _ = trimesh.sample.sample_surface_even(anc.asset.mesh, 4000, seed=0)
    d = transform_points(anc.T_wo, np.concatenate([pts, anc.asset.mesh.vertices])) - c
    along = d @ u
    side = np.linalg.norm(d - along[:, None] * u, axis=1)
    return bool(np.any((along > 0) & (along <= reach) & (side <= radius)))


def held_gripper_path(
    layout: SceneLayout, T_goal: np.ndarray, T_og: np.ndarray, opening: float,
    settings: GoalTrajectorySettings = GoalTrajectorySettings(), target: str = "target", anchor: str = "anchor",
    proxy: GripperProxy | None = None,
) -> np.ndarray | None:
    """``(K, 4, 4)`` insertion path (free space -> ``T_goal``) of the object together with the gripper that
    holds it at ``T_og`` (jaws ``opening`` [m] apart, as in the IK's collision model), or ``None`` when no
    escape at the settings' clearances and seeds clears the anchor.

    The gripper is the grasp sampler's proxy (pads, finger links, palm and wrist column), fixed to the
    object (``scene_with_held_gripper``), so the path keeps the gripper, not only the object, off the
    anchor, table and wall.
    """
    proxy = proxy or GripperProxy()
    wrist = (proxy.wrist_radius, proxy.wrist_length / 2,
             proxy.palm_z - proxy.palm_half[2] - proxy.wrist_length / 2)
    scene = scene_with_held_gripper(layout, T_og, proxy.boxes(opening), target, wrist)
    # Drawn away from the anchor (its bounding-box centre towards the goal's TCP), then undirected.
    anc = {o.name: o for o in layout.objects}[anchor]
    centre = anc.T_wo[:3, :3] @ anc.asset.bounds.mean(axis=0) + anc.T_wo[:3, 3]
    away = (T_goal @ T_og)[:3, 3] - centre
    directed = {"direction": tuple(away / max(np.linalg.norm(away), 1e-9)),
                "w_direction": settings.held_direction_weight}
    for extra in (directed, {}):
        for seed in settings.escape_seeds:
            for c in settings.escape_clearances:
                esc = plan_escape(scene, target, T_goal, anchor,
                                  replace(settings.escape, path_clearance=c, seed=seed, **extra))
                if esc.ok:
                    return esc.insertion()
    return None


def plan_goal_trajectory(
    layout: SceneLayout, T_goal: np.ndarray, settings: GoalTrajectorySettings = GoalTrajectorySettings(),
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
    layout: SceneLayout, T_goal: np.ndarray, path: np.ndarray, settings: GoalTrajectorySettings = GoalTrajectorySettings(),
    target: str = "target", anchor: str = "anchor",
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
    res = _plan_arm_for_goal(layout, T_goal, path, settings, target, anchor)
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
    res2 = _plan_arm_for_goal(layout, T_goal_r, path_r, settings, target, anchor)
    res2.seconds["goal_roll"] = time.perf_counter() - t
    for k, v in res.seconds.items():
        res2.seconds[k] = res2.seconds.get(k, 0.0) + v
    res2.tries = res.tries + [try_] + res2.tries
    if not res2.ok:
        res2.reason = f"{res.reason}; with the goal turned {np.degrees(turn):.0f} deg about its symmetry axis: " \
            f"{res2.reason}"
    res2.goal_roll_deg = float(np.degrees(turn))
    return res2


def _plan_arm_for_goal(
    layout: SceneLayout, T_goal: np.ndarray, path: np.ndarray, settings: GoalTrajectorySettings,
    target: str = "target", anchor: str = "anchor",
) -> GoalTrajectory:
    """``plan_arm_trajectory`` for the given goal only."""
    sec: dict[str, float] = {"grasp": 0.0, "ik": 0.0, "replay": 0.0}
    objs = {o.name: o for o in layout.objects}
    T_start = objs[target].T_wo
    t = time.perf_counter()
    robot = load_xarm7()
    grasps = sample_grasps(objs[target].asset, T_start, T_goal, objs[anchor].asset, objs[anchor].T_wo)
    n_sampled = len(grasps)
    grasps = [g for g in grasps if gripper_clear_of_wall(
        layout, T_goal @ g.T_og, min(robot.stroke, g.width + g.open_margin))]
    sec["grasp"] = time.perf_counter() - t
    if not grasps:
        why = (f"all {n_sampled} parallel-jaw grasps put the gripper inside the wall at the goal" if n_sampled
               else "no collision-free parallel-jaw grasp on the target")
        if n_sampled and up_face_towards_wall(layout, T_start, T_goal):
            why += " (the side that is up at the start faces the wall there: it needs a regrasp turning it over)"
        return GoalTrajectory(False, "grasp", why, path, seconds=sec, T_goal=T_goal)
    reasons: list[str] = []
    tries: list[dict] = []
    failed_step = "ik"
    last_rep = None
    arms: dict[tuple, object] = {}
    base_path = path
    grasps = grasps[: settings.max_grasps]
    # How far the held gripper proxy gets into the anchor along the object's insertion path, per grasp [m].
    path_clears = [path_anchor_clearance(g.T_og, min(robot.stroke, g.width + g.open_margin), base_path,
                                         objs[anchor].asset, objs[anchor].T_wo) for g in grasps]
    held_paths: dict[int, np.ndarray | None] = {}
    if settings.hopeless_path_depth is not None and max(path_clears) < -settings.hopeless_path_depth:
        # Every grasp drives the gripper deep through the anchor on the object's path. Only a path of object
        # and gripper together could still work; when there is none for the least deep grasp, the scene fails
        # here instead of after every grasp, base and collision-blind replay (scissor-0: 2 min, 5 under load).
        t = time.perf_counter()
        gb = int(np.argmax(path_clears))
        g = grasps[gb]
        held_paths[gb] = held_gripper_path(layout, T_goal, g.T_og, min(robot.stroke, g.width + g.open_margin),
                                           settings, target, anchor)
        sec["held_gripper_escape"] = time.perf_counter() - t
        if held_paths[gb] is None:
            why = (f"with each of the {len(grasps)} grasps the gripper passes at least "
                   f"{-max(path_clears) * 1e3:.1f} mm through the anchor along the insertion path, and no escape "
                   f"path of object and gripper together clears it")
            if up_face_towards(layout, T_start, T_goal, target, anchor):
                why += " (the side that is up at the start faces the anchor at the goal: it needs a regrasp " \
                       "turning it over)"
            tries.append({"grasp": gb, "step": "hopeless", "reason": why,
                          "proxy_anchor_clearance_on_path_mm": [round(c * 1e3, 1) for c in path_clears]})
            return GoalTrajectory(False, "grasp", why, base_path, seconds=sec, tries=tries, T_goal=T_goal)
    for gi, g in enumerate(grasps):
        held_path: np.ndarray | None | bool = held_paths.get(gi, False)  # False: not planned yet
        path_clear = round(1e3 * path_clears[gi], 1)
        T_reach = np.stack([T_start @ g.T_og, T_goal @ g.T_og, base_path[0] @ g.T_og])
        # The jaws open only as far as the sampler checked them clear of the table and anchor.
        plan_st = replace(settings.plan, open_margin=g.open_margin)
        b = -1
        for T_wb in grasp_base_poses(layout, T_reach, n=settings.max_bases + settings.spare_bases):
            if b + 1 >= settings.max_bases:
                break
            t = time.perf_counter()
            key = tuple(np.round(T_wb[:3, 3], 4)) + (round(float(np.arctan2(T_wb[1, 0], T_wb[0, 0])), 4),)
            if key not in arms:
                # The replay starts at the home posture, turned about joint 1 where it would be inside the
                # anchor (wine2-3: the gripper 3 cm deep in the rack at every base); a base where no turn
                # is collision-free is left out.
                a = build_arm_scene(layout, robot, T_wb)
                arms[key] = (a, start_posture(a, T_start, target))
            arm, q0 = arms[key]
            if q0 is None:
                tries.append({"grasp": gi, "step": "base", "reason": "home posture in collision at this base",
                              "base_xy": [round(float(v), 3) for v in T_wb[:2, 3]]})
                continue
            b += 1
            path = base_path
            plan = plan_pick_and_place(arm, T_start, path, g.T_og, g.width, plan_st, q_home=q0, target=target)
            avoided = True
            if not plan.ok and settings.held_gripper_escape and "IK failed (insert): at step" in plan.reason:
                # The arm could not follow the object's path: plan the path of object and gripper together.
                reasons.append(plan.reason)
                tries.append({"grasp": gi, "base": b, "step": "ik", "reason": plan.reason})
                t_h = time.perf_counter()
                if held_path is False:
                    held_path = held_gripper_path(layout, T_goal, g.T_og, min(robot.stroke, g.width + plan_st.open_margin),
                                                  settings, target, anchor)
                    sec["held_gripper_escape"] = sec.get("held_gripper_escape", 0.0) + time.perf_counter() - t_h
                if held_path is not None:
                    plan_h = plan_pick_and_place(arm, T_start, held_path, g.T_og, g.width, plan_st, q_home=q0,
                                                 target=target)
                    tries.append({"grasp": gi, "base": b, "step": "held_gripper_ik", "reason": plan_h.reason})
                    if plan_h.ok or "(insert)" not in plan_h.reason:
                        plan, path = plan_h, held_path
                else:
                    tries.append({"grasp": gi, "base": b, "step": "held_gripper_escape",
                                  "reason": "no escape path of object and gripper"})
            if not plan.ok and settings.ik_without_collision_avoidance:
                reasons.append(plan.reason)
                # The replay's contact physics then judges whether arm-anchor contacts spoil it;
                # the result reports whether the collision-avoiding IK was used.
                plan = plan_pick_and_place(arm, T_start, path, g.T_og, g.width,
                                           replace(plan_st, ik=replace(plan_st.ik, collision=False)),
                                           q_home=q0, target=target)
                avoided = False
            sec["ik"] += time.perf_counter() - t
            if not plan.ok:
                reasons.append(plan.reason)
                tries.append({"grasp": gi, "base": b, "step": "ik", "reason": plan.reason,
                              "proxy_anchor_clearance_on_path_mm": path_clear})
                continue
            t = time.perf_counter()
            traj = time_parameterize(plan.q, robot.velocity_limit * settings.speed,
                                     robot.acceleration_limit * settings.speed, robot.jerk_limit, dt=settings.dt,
                                     dwell=plan_dwell(plan, settings))
            rep = replay(arm, traj, plan.gripper, plan.grasp_index, plan.release_index, T_goal, T_start, target,
                         settings.replay)
            sec["replay"] += time.perf_counter() - t
            tries.append({"grasp": gi, "base": b, "step": "replay", "reason": rep.reason, "part": g.part,
                          "collision_avoidance": avoided, "proxy_anchor_clearance_on_path_mm": path_clear})
            if not rep.ok and rep.grasped and settings.replan_in_hand:
                # Closed loop on the in-hand pose: the closing jaws move the object a few mm in the hand, which
                # is enough to jam a handle on a branch or a rim in a slot. The pose measured after the lift
                # re-plans the carry, insertion and release; the pick is kept verbatim, and since the timed
                # segments are rest-to-rest and the simulation deterministic, the replay repeats it exactly.
                T_meas = in_hand_pose(rep, traj, plan)
                dp, dr = pose_errors(T_meas, g.T_og)
                if dp > settings.replan_pos_tol or dr > settings.replan_rot_tol_deg:
                    t = time.perf_counter()
                    plan2 = plan_pick_and_place(arm, T_start, path, g.T_og, g.width,
                                                plan_st if avoided else replace(plan_st, ik=replace(
                                                    plan_st.ik, collision=False)),
                                                q_home=q0, target=target, T_og_place=T_meas, pick_from=plan)
                    sec["ik"] += time.perf_counter() - t
                    try_ = {"grasp": gi, "base": b, "step": "replan", "in_hand_shift_mm": round(dp * 1e3, 1),
                            "in_hand_shift_deg": round(dr, 1), "part": g.part, "collision_avoidance": avoided}
                    if not plan2.ok:
                        try_["reason"] = plan2.reason
                        reasons.append(f"replan: {plan2.reason}")
                    else:
                        t = time.perf_counter()
                        traj2 = time_parameterize(plan2.q, robot.velocity_limit * settings.speed,
                                                  robot.acceleration_limit * settings.speed, robot.jerk_limit,
                                                  dt=settings.dt, dwell=plan_dwell(plan2, settings))
                        rep2 = replay(arm, traj2, plan2.gripper, plan2.grasp_index, plan2.release_index, T_goal,
                                      T_start, target, settings.replay)
                        sec["replay"] += time.perf_counter() - t
                        repeat = pose_errors(in_hand_pose(rep2, traj2, plan2), T_meas)[0] if rep2.grasped else None
                        try_.update(reason=rep2.reason,
                                    in_hand_repeat_mm=None if repeat is None else round(repeat * 1e3, 2))
                        rep = rep2
                    tries.append(try_)
            tries[-1]["held_gripper_path"] = path is not base_path
            if rep.ok:
                return GoalTrajectory(True, "", "", path, replay=rep, seconds=sec, ik_collision_avoidance=avoided,
                                      tries=tries, T_goal=T_goal)
            failed_step, last_rep = "replay", rep
            reasons.append(f"replay: {rep.reason}")
    if not reasons:
        n_home = sum(t.get("step") == "base" for t in tries)
        why = "no base placement reaches both the grasp and the goal" + (
            f" ({n_home} left out: the home posture collides there)" if n_home else "")
        return GoalTrajectory(False, "ik", why, base_path, seconds=sec, tries=tries, T_goal=T_goal)
    n = len(reasons)
    return GoalTrajectory(False, failed_step, f"{n} base/grasp tries failed; first: {reasons[0] if reasons else ''}; "
                          f"last: {reasons[-1] if reasons else ''}", base_path, replay=last_rep, seconds=sec, tries=tries,
                          T_goal=T_goal)
