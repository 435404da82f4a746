"""xArm7 pick-and-place along an insertion path: the TCP targets of ``arm_plan`` solved by mink IK.

Each Cartesian waypoint is solved by differential IK (``arm_ik``, QP solver daqp), chain-seeded
from its neighbour, under joint limits and collision avoidance between the arm/gripper and the
anchor, table and wall; the free-space parts are joint-space paths (``free_path``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from ..geometry.se3 import make_T
from .arm_collision import ArmCollisionChecker
from .arm_ik import arm_ik, goal_seeds, ik_seeds, set_opening
from .arm_plan import PHASES, ArmPlan, PlanSettings
from .arm_scene import ArmScene, set_arm
from .free_path import FreePath, over_heights, over_the_top_height
from .ik import IKResult, solve_chain
from .interpolation import interpolate_poses, resample_path

_DEFAULT_SETTINGS = PlanSettings()  # frozen: one instance serves every call


def plan_pick_and_place(
    arm: ArmScene, T_wo_start: np.ndarray, insertion: np.ndarray, T_og: np.ndarray, grasp_width: float,
    settings: PlanSettings = _DEFAULT_SETTINGS, q_home: np.ndarray | None = None, target: str = "target",
    T_og_place: np.ndarray | None = None, pick_from: ArmPlan | None = None,
) -> ArmPlan:
    """Joint waypoints that pick ``target`` at ``T_wo_start`` with grasp ``T_og`` and carry it along ``insertion``.

    The constrained parts are solved first, each from its key configuration: the goal
    (IK from several seeds, ``ik_seeds``), then the insertion path backwards from it and
    the retreat forwards (chain-seeded Cartesian waypoints ``step`` apart); the grasp
    (seeded by the insertion start and ``ik_seeds``), the approach backwards from it and
    the lift forwards. The free parts (home -> pre-grasp, lift -> insertion start) are
    straight joint-space segments when they are collision-free (``ArmCollisionChecker``,
    the held object included), else they pass over the top: up to ``carry_clearance``
    above the fixed objects, across, and down.

    Args:
        arm: the scene with the robot.
        T_wo_start: ``(4, 4)`` the object's start pose.
        insertion: ``(K, 4, 4)`` object poses from free space into the goal (``insertion[-1]`` is the goal).
        T_og: ``(4, 4)`` gripper TCP pose in the object frame.
        grasp_width: object width between the jaws [m].
        settings: plan geometry and IK settings.
        q_home: start configuration (default the robot's home).
        target: the grasped object's name (left out of collision avoidance).
        T_og_place: ``(4, 4)`` TCP in the object frame used from the carry on (default ``T_og``): the
            in-hand pose measured after the lift, when the closing jaws moved the object in the hand.
        pick_from: an earlier plan whose waypoints up to the end of its lift are reused verbatim (the
            same pick), so that only the carry, insertion, release and retreat are solved again.

    Returns:
        An ``ArmPlan``; on an IK failure ``ok`` is False and ``reason`` names the phase.
    """
    T_og_pick = np.asarray(T_og, float)
    T_og = T_og_pick if T_og_place is None else np.asarray(T_og_place, float)
    q0 = arm.robot.home if q_home is None else np.asarray(q_home, float)
    planner = _PickAndPlace(arm, np.asarray(T_wo_start), np.asarray(insertion, float), T_og_pick, T_og, grasp_width,
                            settings, q0, target)
    return planner.plan(pick_from)


@dataclass
class _Place:
    """The solved constrained part at the goal: the insertion path (``insert[-1]`` at the goal) and the retreat."""

    insert: list[IKResult]
    retreat: list[IKResult]

    @property
    def goal(self) -> IKResult:
        return self.insert[-1]


@dataclass
class _Pick:
    """The solved pick: the grasp, the approach (from the grasp back to the pre-grasp), the lift, and the free
    paths home -> pre-grasp and lift -> insertion start."""

    grasp: IKResult
    approach_back: list[IKResult]
    lift: list[IKResult]
    to_pregrasp: list[np.ndarray]
    carry: list[np.ndarray]


class _PickAndPlace:
    """One pick-and-place plan: the scene, IK, collision checker and grasp its phases share, and the
    waypoints ``(q, T_wg, phase, ik_seconds, pos_err, rot_err_deg)`` solved so far (home excluded)."""

    def __init__(self, arm: ArmScene, T_wo_start: np.ndarray, insertion: np.ndarray, T_og_pick: np.ndarray,
                 T_og: np.ndarray, grasp_width: float, settings: PlanSettings, q0: np.ndarray, target: str):
        st = settings
        self.arm, self.robot, self.st, self.target = arm, arm.robot, st, target
        self.T_wo_start, self.insertion, self.T_og_pick, self.T_og = T_wo_start, insertion, T_og_pick, T_og
        self.grasp_width, self.q0 = grasp_width, q0
        self.tight = (st.insert_pos_tol, st.insert_rot_tol_deg)
        self.ik = arm_ik(arm, st.ik, exclude=target)
        # The pads as open as while approaching: the held pads are pushed about that far apart by the
        # object's other faces in the replay, and it is the opening the grasp sampler kept clear of the anchor.
        set_opening(self.ik, arm, min(self.robot.stroke, grasp_width + st.open_margin))
        self.check = ArmCollisionChecker(arm, target)
        self.check.rest_object(T_wo_start)
        self.d = mujoco.MjData(arm.model)
        set_arm(arm, self.d, q0)
        self.T_home = arm.tcp_pose(self.d)
        self.free = FreePath(self.ik, self.check, self.fk, st)
        self.wps: list[tuple[np.ndarray, np.ndarray, int, float, float, float]] = []

    def fk(self, q: np.ndarray) -> np.ndarray:
        """``T_wg`` of the TCP at arm configuration ``q``."""
        self.d.qpos[self.arm.qadr] = q
        mujoco.mj_kinematics(self.arm.model, self.d)
        return self.arm.tcp_pose(self.d)

    def plan(self, pick_from: ArmPlan | None) -> ArmPlan:
        """Goal, insertion and retreat first, then the pick (or ``pick_from``'s) and the free paths."""
        t = time.perf_counter()
        place, why = self._place()
        if place is None:
            return self._result(why)
        if pick_from is not None:
            return self._replan_place(pick_from, place)
        pick, why = self._pick(place.insert[0].q)
        if pick is None:
            return self._result(f"IK failed {why or '(approach): no seed'}")
        secs = (time.perf_counter() - t) / max(1, len(place.insert) + len(place.retreat) + len(pick.approach_back)
                                              + len(pick.lift) + 2)
        self._add(pick.to_pregrasp, "pregrasp", secs)
        app = pick.approach_back[::-1][1:] + [pick.grasp]
        self._add([r.q for r in app], "approach", secs, app)
        self._add([pick.grasp.q], "close", secs, [pick.grasp])
        self._add([r.q for r in pick.lift], "lift", secs, pick.lift)
        self._add(pick.carry, "carry", secs)
        self._add_place(place, secs)
        return self._result("")

    def _place(self) -> tuple[_Place | None, str]:
        """The goal, the insertion path back from it and the retreat; else ``(None, reason)``."""
        st = self.st
        T_goal = self.insertion[-1] @ self.T_og
        ins_T = resample_path(np.stack([T @ self.T_og for T in self.insertion]), st.step, st.step_rot_deg)[:-1] \
            if len(self.insertion) > 1 else []
        ins_r, why = self._follow_insertion(T_goal, ins_T)
        if ins_r is None:
            return None, f"IK failed (insert): {why}"
        T_ret = T_goal @ make_T(t=[0, 0, -st.retreat])
        ret_r, why = solve_chain(self.ik, ins_r[-1].q, interpolate_poses(T_goal, T_ret, st.step, st.step_rot_deg),
                                 (st.free_pos_tol, st.free_rot_tol_deg))
        if why:
            return None, f"IK failed (retreat): {why}"
        return _Place(ins_r, ret_r), ""

    def _follow_insertion(self, T_goal: np.ndarray, ins_T: list[np.ndarray]) -> tuple[list[IKResult] | None, str]:
        """IK results along ``ins_T`` and at the goal, from the first goal seed (``goal_seeds``) whose goal
        configuration is followed back along the insertion, or as far as the object is clear of everything
        (the free carry takes over there); else ``(None, the first failure)``."""
        st, ik = self.st, self.ik
        first_fail = ""
        for seed in goal_seeds(self.arm, ik, st.ik, T_goal, self.tight):
            r_goal = ik.solve(T_goal, seed, *self.tight)
            if not r_goal.ok:
                first_fail = first_fail or f"goal: {r_goal.reason}"
                continue
            back, why = solve_chain(ik, r_goal.q, ins_T[::-1], self.tight)
            if why:
                # Following stopped at ins_T[-1 - len(back)]; the free carry may take over at the last
                # followed pose if the object is clear of everything there.
                T_last = (ins_T[-len(back)] if back else T_goal) @ np.linalg.inv(self.T_og)
                clear = self.check.object_clearance(T_last, st.follow_clearance)
                if clear < st.follow_clearance:
                    first_fail = first_fail or f"{why} (object {clear * 1e3:.1f} mm from the environment there)"
                    continue
            return back[::-1] + [r_goal], ""
        return None, first_fail

    def _pick(self, q_in0: np.ndarray) -> tuple[_Pick | None, str]:
        """The pick from the first of up to ``grasp_postures`` distinct grasp configurations (seeded by the
        insertion start's ``q_in0`` and ``ik_seeds``) from which the approach, lift and both free paths are
        solved: the elbow of one posture may meet the table on the approach or find no way over the top."""
        st, ik = self.st, self.ik
        T_grasp = self.T_wo_start @ self.T_og_pick
        T_pre = T_grasp @ make_T(t=[0, 0, -st.pregrasp])
        T_lift = make_T(t=[0, 0, st.lift]) @ T_grasp
        z_over = over_the_top_height(self.arm, self.insertion[0], self.T_og, self.target, st.carry_clearance)
        pick_fail, tried = "", list[np.ndarray]()
        for seed in ik_seeds(self.arm, T_grasp, [q_in0]):
            if len(tried) >= st.grasp_postures:
                break
            r_grasp = ik.solve(T_grasp, seed, *self.tight)
            if not r_grasp.ok:
                pick_fail = pick_fail or f"(approach): grasp: {r_grasp.reason}"
                continue
            if any(np.abs(r_grasp.q - q).max() < 0.05 for q in tried):
                continue
            tried.append(r_grasp.q)
            pick, why = self._pick_at(r_grasp, T_grasp, T_pre, T_lift, z_over, q_in0)
            if pick is not None:
                return pick, ""
            pick_fail = pick_fail or why
        return None, pick_fail

    def _pick_at(self, r_grasp: IKResult, T_grasp: np.ndarray, T_pre: np.ndarray, T_lift: np.ndarray,
                 z_over: float, q_in0: np.ndarray) -> tuple[_Pick | None, str]:
        """The approach, lift and free paths around the grasp configuration ``r_grasp``; else ``(None, reason)``."""
        st, ik, fk = self.st, self.ik, self.fk
        app_back, why = solve_chain(ik, r_grasp.q, interpolate_poses(T_grasp, T_pre, st.step, st.step_rot_deg),
                                    self.tight)
        if why:
            return None, f"(approach): {why}"
        lift_r, why = solve_chain(ik, r_grasp.q, interpolate_poses(T_grasp, T_lift, st.step, st.step_rot_deg),
                                  self.tight)
        if why:
            return None, f"(lift): {why}"
        q_pre = app_back[-1].q if app_back else r_grasp.q
        to_pre, why = self.free.path(self.q0, q_pre, None, over_heights(
            max(z_over, st.hover_z), fk(self.q0)[2, 3], fk(q_pre)[2, 3], clearance=st.carry_clearance))
        if why:
            return None, f"(pregrasp): {why}"
        q_lift = lift_r[-1].q if lift_r else r_grasp.q
        carry, why = self._carry(q_lift, q_in0, z_over)
        if why:
            return None, f"(carry): {why}"
        return _Pick(r_grasp, app_back, lift_r, to_pre, carry), ""

    def _carry(self, q_from: np.ndarray, q_to: np.ndarray, z_over: float) -> tuple[list[np.ndarray], str]:
        """The free path of the held object from ``q_from`` to ``q_to`` (the insertion start)."""
        return self.free.path(q_from, q_to, self.T_og, over_heights(
            z_over, self.fk(q_from)[2, 3], self.fk(q_to)[2, 3], clearance=self.st.carry_clearance))

    def _replan_place(self, pick: ArmPlan, place: _Place) -> ArmPlan:
        """The plan with the pick (home .. end of lift) taken from ``pick`` and the carry solved again."""
        lift = np.flatnonzero(pick.phase <= PHASES.index("lift"))
        k_end = int(lift[-1])
        for i in range(1, k_end + 1):
            self.wps.append((pick.q[i], pick.T_wg[i], int(pick.phase[i]), float(pick.ik_seconds[i]),
                             float(pick.pos_err[i]), float(pick.rot_err_deg[i])))
        z_over = over_the_top_height(self.arm, self.insertion[0], self.T_og, self.target, self.st.carry_clearance)
        carry, why = self._carry(pick.q[k_end], place.insert[0].q, z_over)
        if why:
            return self._result(f"IK failed (carry): {why}")
        secs = float(np.mean(pick.ik_seconds))
        self._add(carry, "carry", secs)
        self._add_place(place, secs)
        return self._result("")

    def _add_place(self, place: _Place, secs: float) -> None:
        for name, rs in (("insert", place.insert[1:]), ("release", [place.goal]), ("retreat", place.retreat)):
            self._add([r.q for r in rs], name, secs, rs)

    def _add(self, qs: list[np.ndarray], phase: str, secs: float, results: list[IKResult] | None = None) -> None:
        for i, q in enumerate(qs):
            r = results[i] if results is not None else None
            self.wps.append((q, self.fk(q), PHASES.index(phase), secs, r.pos_err if r else 0.0,
                             r.rot_err_deg if r else 0.0))

    def _result(self, reason: str) -> ArmPlan:
        """The ``ArmPlan`` of home and the waypoints so far; ``reason`` empty when they are the whole plan."""
        st, robot, grasp_width = self.st, self.robot, self.grasp_width
        open_ctrl = robot.gripper_ctrl(min(robot.stroke, grasp_width + st.open_margin))
        qs, Ts, ph = [self.q0], [self.T_home], [PHASES.index("home")]
        secs, pe, re = [0.0], [0.0], [0.0]
        for q, T, p, s, e1, e2 in self.wps:
            qs.append(q)
            Ts.append(T)
            ph.append(p)
            secs.append(s)
            pe.append(e1)
            re.append(e2)
        ph_arr = np.array(ph)
        i_close, i_release = PHASES.index("close"), PHASES.index("release")
        gi = int(np.flatnonzero(ph_arr == i_close)[0]) if np.any(ph_arr == i_close) else -1
        ri = int(np.flatnonzero(ph_arr == i_release)[0]) if np.any(ph_arr == i_release) else -1
        grip = np.full(len(qs), open_ctrl)
        if gi >= 0:
            grip[gi:(ri if ri >= 0 else len(qs))] = robot.gripper_ctrl(max(0.0, grasp_width - st.squeeze))
        return ArmPlan(not reason, reason, np.stack(qs), np.stack(Ts), grip, ph_arr, gi, ri,
                       np.array(secs), np.array(pe), np.array(re))
