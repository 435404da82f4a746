"""The arm part of stage (d) for one goal: grasps and base placements tried in turn until a replay lands it.

For each grasp (best first) and each base placement that reaches it (``grasp_base_poses``): the
pick-and-place IK, with two fallbacks (the path of object and gripper together when the arm cannot
follow the object's own path; the IK without collision avoidance, the replay judging), then the
ruckig timing and the replay, and a re-plan for the in-hand pose measured after the lift. Every
attempt is recorded (``Attempt``, ``ReplanAttempt``) in ``GoalTrajectory.tries``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from ..geometry.se3 import T_from_pos_quat, inv_T, pose_error_rotvec
from ..robots.xarm7 import RobotModel, load_xarm7
from ..sim.scene import SceneLayout
from .arm_collision import start_posture
from .arm_plan import PHASES, ArmPlan, PlanSettings
from .arm_scene import ArmScene, build_arm_scene
from .base_placement import grasp_base_poses
from .goal_escape import held_gripper_path
from .goal_settings import GoalTrajectorySettings
from .grasp_at_goal import gripper_clear_of_wall, up_face_towards, up_face_towards_wall
from .grasp_pose import path_anchor_clearance, sample_grasps
from .pick_and_place import plan_pick_and_place
from .replay import ReplayResult, replay
from .timing import time_parameterize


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
        tries: one dict per escape / grasp / base / replay try (diagnostics; the arm's are ``Attempt.as_dict``).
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


class _Unset:
    def __repr__(self) -> str:
        return "UNSET"


UNSET: Any = _Unset()  # a field of an attempt that does not apply to it (left out of ``as_dict``)


class _Record:
    def as_dict(self) -> dict:
        """The attempt as recorded in ``GoalTrajectory.tries``: its set fields, in field order."""
        record: Any = self  # a dataclass (the subclasses)
        return {f.name: v for f in fields(record) if (v := getattr(self, f.name)) is not UNSET}


@dataclass(kw_only=True)
class Attempt(_Record):
    """One attempt of a grasp (at a base placement).

    Attributes:
        grasp: index of the grasp (best first).
        base: index of the base placement among those tried for the grasp.
        step: ``hopeless`` (no grasp can follow the path), ``base`` (home posture in collision there),
            ``ik``, ``held_gripper_ik``, ``held_gripper_escape`` or ``replay``: what was tried.
        reason: why it failed, else ``""``.
        part: the grasped part (annotations).
        collision_avoidance: the plan was solved with the collision limit.
        proxy_anchor_clearance_on_path_mm: the gripper proxy's clearance from the anchor along the insertion
            path [mm] (negative: inside); for ``hopeless``, of every grasp.
        base_xy: the base's position [m].
        held_gripper_path: the plan follows the path of object and gripper together (``held_gripper_path``).
    """

    grasp: int
    base: int = UNSET
    step: str
    reason: str
    part: str = UNSET
    collision_avoidance: bool = UNSET
    proxy_anchor_clearance_on_path_mm: float | list[float] = UNSET
    base_xy: list[float] = UNSET
    held_gripper_path: bool = UNSET


@dataclass(kw_only=True)
class ReplanAttempt(_Record):
    """A re-plan of carry, insertion and release for the in-hand pose measured after the lift, and its replay.

    Attributes:
        grasp, base, step, part, collision_avoidance, held_gripper_path: as in ``Attempt``.
        in_hand_shift_mm, in_hand_shift_deg: the measured in-hand pose's distance from the planned grasp.
        reason: why the re-plan or its replay failed, else ``""``.
        in_hand_repeat_mm: how far the in-hand pose of the second replay is from the first's (``None``:
            nothing held); unset when the re-plan failed.
    """

    grasp: int
    base: int
    step: str = "replan"
    in_hand_shift_mm: float
    in_hand_shift_deg: float
    part: str
    collision_avoidance: bool
    reason: str = UNSET
    in_hand_repeat_mm: float | None = UNSET
    held_gripper_path: bool = UNSET


def in_hand_pose(rep: ReplayResult, traj, plan: ArmPlan) -> np.ndarray:
    """``(4, 4)`` TCP in the object frame measured in the replay at the end of the plan's lift."""
    k_end = int(np.flatnonzero(plan.phase <= PHASES.index("lift"))[-1])
    k = min(int(np.searchsorted(rep.t, traj.waypoint_times[k_end] - 1e-9)), len(rep.t) - 1)
    p_o, p_g = rep.object_pose[k], rep.ee_pose[k]
    return inv_T(T_from_pos_quat(p_o[:3], p_o[3:])) @ T_from_pos_quat(p_g[:3], p_g[3:])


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


def plan_arm_for_goal(
    layout: SceneLayout, T_goal: np.ndarray, path: np.ndarray, settings: GoalTrajectorySettings,
    target: str = "target", anchor: str = "anchor",
) -> GoalTrajectory:
    """Grasps and bases in turn, for the goal ``T_goal`` and insertion ``path``, until a replay reaches the goal
    (``plan_arm_trajectory`` without the turned goal)."""
    return _GoalArm(layout, T_goal, path, settings, target, anchor).plan()


class _GoalArm:
    """One goal's search over grasps and bases: the scenes built so far, the paths of object and gripper
    together, the attempts, failure reasons and wall times."""

    def __init__(self, layout: SceneLayout, T_goal: np.ndarray, path: np.ndarray, settings: GoalTrajectorySettings,
                 target: str, anchor: str):
        self.layout, self.T_goal, self.base_path, self.st = layout, T_goal, path, settings
        self.target, self.anchor = target, anchor
        self.objs = {o.name: o for o in layout.objects}
        self.T_start = self.objs[target].T_wo
        self.sec: dict[str, float] = {"grasp": 0.0, "ik": 0.0, "replay": 0.0}
        self.attempts: list[Attempt | ReplanAttempt] = []
        self.reasons: list[str] = []
        self.failed_step = "ik"
        self.last_rep: ReplayResult | None = None
        self.arms: dict[tuple, tuple[ArmScene, np.ndarray | None]] = {}
        self.held_paths: dict[int, np.ndarray | None] = {}
        self.robot: RobotModel  # loaded by ``plan`` (its time counts towards the grasp step)

    def plan(self) -> GoalTrajectory:
        st, layout, T_goal, anc = self.st, self.layout, self.T_goal, self.objs[self.anchor]
        t = time.perf_counter()
        self.robot = load_xarm7()
        grasps = sample_grasps(self.objs[self.target].asset, self.T_start, T_goal, anc.asset, anc.T_wo)
        n_sampled = len(grasps)
        grasps = [g for g in grasps if gripper_clear_of_wall(layout, T_goal @ g.T_og, self._opening(g))]
        self.sec["grasp"] = time.perf_counter() - t
        if not grasps:
            return self._result(False, "grasp", self._no_grasp_reason(n_sampled))
        grasps = grasps[: st.max_grasps]
        # How far the held gripper proxy gets into the anchor along the object's insertion path, per grasp [m].
        path_clears = [path_anchor_clearance(g.T_og, self._opening(g), self.base_path, anc.asset, anc.T_wo)
                       for g in grasps]
        if st.hopeless_path_depth is not None and max(path_clears) < -st.hopeless_path_depth:
            hopeless = self._hopeless(grasps, path_clears)
            if hopeless is not None:
                return hopeless
        for gi, g in enumerate(grasps):
            done = self._try_grasp(gi, g, round(1e3 * path_clears[gi], 1))
            if done is not None:
                return done
        if not self.reasons:
            n_home = sum(a.step == "base" for a in self.attempts)
            why = "no base placement reaches both the grasp and the goal" + (
                f" ({n_home} left out: the home posture collides there)" if n_home else "")
            return self._result(False, "ik", why)
        return self._result(False, self.failed_step, f"{len(self.reasons)} base/grasp tries failed; first: "
                            f"{self.reasons[0]}; last: {self.reasons[-1]}", replay=self.last_rep)

    def _result(self, ok: bool, failed_step: str, reason: str, path: np.ndarray | None = None,
                **kw) -> GoalTrajectory:
        return GoalTrajectory(ok, failed_step, reason, self.base_path if path is None else path, seconds=self.sec,
                              tries=[a.as_dict() for a in self.attempts], T_goal=self.T_goal, **kw)

    def _opening(self, g) -> float:
        """The jaw opening of grasp ``g`` while approaching (as far as the sampler checked them clear)."""
        return min(self.robot.stroke, g.width + g.open_margin)

    def _no_grasp_reason(self, n_sampled: int) -> str:
        why = (f"all {n_sampled} parallel-jaw grasps put the gripper inside the wall at the goal" if n_sampled
               else "no collision-free parallel-jaw grasp on the target")
        if n_sampled and up_face_towards_wall(self.layout, self.T_start, self.T_goal):
            why += " (the side that is up at the start faces the wall there: it needs a regrasp turning it over)"
        return why

    def _hopeless(self, grasps: list, path_clears: list[float]) -> GoalTrajectory | None:
        """Every grasp drives the gripper deep through the anchor on the object's path: only a path of object
        and gripper together could still work, and without one for the least deep grasp the goal fails here
        rather than after every grasp, base and collision-blind replay."""
        gb = int(np.argmax(path_clears))
        if self._held_path(gb, grasps[gb]) is not None:
            return None
        why = (f"with each of the {len(grasps)} grasps the gripper passes at least "
               f"{-max(path_clears) * 1e3:.1f} mm through the anchor along the insertion path, and no escape "
               f"path of object and gripper together clears it")
        if up_face_towards(self.layout, self.T_start, self.T_goal, self.target, self.anchor):
            why += " (the side that is up at the start faces the anchor at the goal: it needs a regrasp " \
                   "turning it over)"
        self.attempts.append(Attempt(grasp=gb, step="hopeless", reason=why,
                                     proxy_anchor_clearance_on_path_mm=[round(c * 1e3, 1) for c in path_clears]))
        return self._result(False, "grasp", why)

    def _held_path(self, gi: int, g) -> np.ndarray | None:
        """The insertion path of object and gripper together for grasp ``gi`` (planned once)."""
        if gi not in self.held_paths:
            t = time.perf_counter()
            self.held_paths[gi] = held_gripper_path(self.layout, self.T_goal, g.T_og, self._opening(g), self.st,
                                                    self.target, self.anchor)
            self.sec["held_gripper_escape"] = self.sec.get("held_gripper_escape", 0.0) + time.perf_counter() - t
        return self.held_paths[gi]

    def _arm_at(self, T_wb: np.ndarray) -> tuple[ArmScene, np.ndarray | None]:
        """The scene with the robot at ``T_wb`` and its start posture (``None``: none is collision-free)."""
        key = tuple(np.round(T_wb[:3, 3], 4)) + (round(float(np.arctan2(T_wb[1, 0], T_wb[0, 0])), 4),)
        if key not in self.arms:
            # The replay starts at the home posture, turned about joint 1 where it would be inside the anchor;
            # a base where no turn is collision-free is left out.
            a = build_arm_scene(self.layout, self.robot, T_wb)
            self.arms[key] = (a, start_posture(a, self.T_start, self.target))
        return self.arms[key]

    def _try_grasp(self, gi: int, g, path_clear: float) -> GoalTrajectory | None:
        """Grasp ``g`` at up to ``max_bases`` base placements; the result when a replay reached the goal."""
        st = self.st
        T_reach = np.stack([self.T_start @ g.T_og, self.T_goal @ g.T_og, self.base_path[0] @ g.T_og])
        # The jaws open only as far as the sampler checked them clear of the table and anchor.
        plan_st = replace(st.plan, open_margin=g.open_margin)
        b = -1
        for T_wb in grasp_base_poses(self.layout, T_reach, n=st.max_bases + st.spare_bases):
            if b + 1 >= st.max_bases:
                break
            t = time.perf_counter()
            arm, q0 = self._arm_at(T_wb)
            if q0 is None:
                self.attempts.append(Attempt(grasp=gi, step="base", reason="home posture in collision at this base",
                                             base_xy=[round(float(v), 3) for v in T_wb[:2, 3]]))
                continue
            b += 1
            plan, path, avoided = self._plan(gi, b, g, arm, q0, plan_st)
            self.sec["ik"] += time.perf_counter() - t
            if not plan.ok:
                self.reasons.append(plan.reason)
                self.attempts.append(Attempt(grasp=gi, base=b, step="ik", reason=plan.reason,
                                             proxy_anchor_clearance_on_path_mm=path_clear))
                continue
            rep = self._replay(gi, b, g, arm, q0, plan, path, plan_st, avoided, path_clear)
            self.attempts[-1].held_gripper_path = path is not self.base_path
            if rep.ok:
                return self._result(True, "", "", path, replay=rep, ik_collision_avoidance=avoided)
            self.failed_step, self.last_rep = "replay", rep
            self.reasons.append(f"replay: {rep.reason}")
        return None

    def _plan(self, gi: int, b: int, g, arm: ArmScene, q0: np.ndarray,
              plan_st: PlanSettings) -> tuple[ArmPlan, np.ndarray, bool]:
        """The pick-and-place plan with its fallbacks: ``(plan, insertion path, collision avoidance used)``."""
        st, path = self.st, self.base_path
        plan = plan_pick_and_place(arm, self.T_start, path, g.T_og, g.width, plan_st, q_home=q0, target=self.target)
        avoided = True
        if not plan.ok and st.held_gripper_escape and "IK failed (insert): at step" in plan.reason:
            plan, path = self._plan_held(gi, b, g, arm, q0, plan_st, plan)
        if not plan.ok and st.ik_without_collision_avoidance:
            self.reasons.append(plan.reason)
            # The replay's contact physics then judges whether arm-anchor contacts spoil it;
            # the result reports whether the collision-avoiding IK was used.
            plan = plan_pick_and_place(arm, self.T_start, path, g.T_og, g.width, _without_collision(plan_st),
                                       q_home=q0, target=self.target)
            avoided = False
        return plan, path, avoided

    def _plan_held(self, gi: int, b: int, g, arm: ArmScene, q0: np.ndarray, plan_st: PlanSettings,
                   plan: ArmPlan) -> tuple[ArmPlan, np.ndarray]:
        """The arm could not follow the object's path: the plan along the path of object and gripper together,
        where it gets past the insertion; else ``plan`` on the object's path."""
        self.reasons.append(plan.reason)
        self.attempts.append(Attempt(grasp=gi, base=b, step="ik", reason=plan.reason))
        held_path = self._held_path(gi, g)
        if held_path is None:
            self.attempts.append(Attempt(grasp=gi, base=b, step="held_gripper_escape",
                                         reason="no escape path of object and gripper"))
            return plan, self.base_path
        plan_h = plan_pick_and_place(arm, self.T_start, held_path, g.T_og, g.width, plan_st, q_home=q0,
                                     target=self.target)
        self.attempts.append(Attempt(grasp=gi, base=b, step="held_gripper_ik", reason=plan_h.reason))
        if plan_h.ok or "(insert)" not in plan_h.reason:
            return plan_h, held_path
        return plan, self.base_path

    def _timed_replay(self, arm: ArmScene, plan: ArmPlan):
        """``(trajectory, replay)`` of ``plan``: ruckig timing at ``speed``, then the replay."""
        st, robot = self.st, self.robot
        t = time.perf_counter()
        traj = time_parameterize(plan.q, robot.velocity_limit * st.speed, robot.acceleration_limit * st.speed,
                                 robot.jerk_limit, dt=st.dt, dwell=plan_dwell(plan, st))
        rep = replay(arm, traj, plan.gripper, plan.grasp_index, plan.release_index, self.T_goal, self.T_start,
                     self.target, st.replay)
        self.sec["replay"] += time.perf_counter() - t
        return traj, rep

    def _replay(self, gi: int, b: int, g, arm: ArmScene, q0: np.ndarray, plan: ArmPlan, path: np.ndarray,
                plan_st: PlanSettings, avoided: bool, path_clear: float) -> ReplayResult:
        """The replay of ``plan``, and when it failed with the object in the hand, the replay of the plan
        re-planned for the in-hand pose."""
        traj, rep = self._timed_replay(arm, plan)
        self.attempts.append(Attempt(grasp=gi, base=b, step="replay", reason=rep.reason, part=g.part,
                                     collision_avoidance=avoided, proxy_anchor_clearance_on_path_mm=path_clear))
        if rep.ok or not rep.grasped or not self.st.replan_in_hand:
            return rep
        # Closed loop on the in-hand pose: the closing jaws move the object a few mm in the hand, which is
        # enough to jam a handle on a branch or a rim in a slot. The pose measured after the lift re-plans the
        # carry, insertion and release; the pick is kept verbatim, and since the timed segments are
        # rest-to-rest and the simulation deterministic, the replay repeats it exactly.
        T_meas = in_hand_pose(rep, traj, plan)
        dp, dr = pose_error_rotvec(T_meas, g.T_og)
        if not (dp > self.st.replan_pos_tol or dr > self.st.replan_rot_tol_deg):
            return rep
        t = time.perf_counter()
        plan2 = plan_pick_and_place(arm, self.T_start, path, g.T_og, g.width,
                                    plan_st if avoided else _without_collision(plan_st),
                                    q_home=q0, target=self.target, T_og_place=T_meas, pick_from=plan)
        self.sec["ik"] += time.perf_counter() - t
        again = ReplanAttempt(grasp=gi, base=b, in_hand_shift_mm=round(dp * 1e3, 1), in_hand_shift_deg=round(dr, 1),
                              part=g.part, collision_avoidance=avoided)
        if not plan2.ok:
            again.reason = plan2.reason
            self.reasons.append(f"replan: {plan2.reason}")
        else:
            traj2, rep2 = self._timed_replay(arm, plan2)
            repeat = pose_error_rotvec(in_hand_pose(rep2, traj2, plan2), T_meas)[0] if rep2.grasped else None
            again.reason = rep2.reason
            again.in_hand_repeat_mm = None if repeat is None else round(repeat * 1e3, 2)
            rep = rep2
        self.attempts.append(again)
        return rep


def _without_collision(plan_st: PlanSettings) -> PlanSettings:
    """``plan_st`` with the IK's collision limit off."""
    return replace(plan_st, ik=replace(plan_st.ik, collision=False))
