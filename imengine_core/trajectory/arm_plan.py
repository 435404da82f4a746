"""The xArm7 pick-and-place plan: its geometry settings, phases, result, and the TCP targets of each phase.

A relative grasp ``T_og`` and the object's insertion path give gripper (TCP) targets
``T_wg = T_wo @ T_og`` for pre-grasp -> grasp -> close -> lift -> carry -> insertion -> release
-> retreat (``cartesian_targets``); ``pick_and_place`` solves them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from ..geometry.se3 import make_T
from .arm_ik import ArmIKSettings
from .interpolation import interpolate_poses, resample_path


@dataclass(frozen=True)
class PlanSettings:
    """Pick-and-place geometry.

    Attributes:
        pregrasp: stand-off along the TCP approach axis before grasping [m].
        lift: straight lift of the grasped object before carrying [m].
        retreat: withdrawal along the approach axis after release [m].
        step: spacing of Cartesian waypoints [m].
        step_rot_deg: angular spacing of Cartesian waypoints [deg].
        open_margin: jaw opening beyond the grasp width while approaching [m].
        squeeze: jaw command below the grasp width while holding [m] (the pads press with the actuator's
            stiffness times half of it instead of driving to fully closed against the held object).
        hover_z: height of the hover pose above the pre-grasp that the arm reaches first [m].
        carry_clearance: the carried object passes this far above the fixed objects [m].
        over_the_top: carry over the fixed objects (``carry_clearance``) rather than straight.
        via_tries: random via configurations tried when a free joint-space segment collides, before
            going over the top.
        follow_clearance: the arm follows the insertion path from the goal back at least until the object is
            this far from the anchor, table and wall [m]; where the IK cannot follow it further the rest
            of the path is left to the free carry (the object is clear of the constraint there).
        free_pos_tol: IK position tolerance in free space (pre-grasp, carry, retreat) [m]; grasping,
            lifting and insertion use ``ik.loop.pos_tol``.
        free_rot_tol_deg: IK rotation tolerance in free space [deg].
        insert_pos_tol: IK position tolerance accepted along the insertion path and at the goal when the
            iteration stalls short of ``ik.loop.pos_tol`` (e.g. at the fingers' collision limit) [m].
        insert_rot_tol_deg: the same for rotation [deg].
        grasp_postures: distinct arm configurations at the grasp tried for the pick (approach, lift and the
            free segments) before the plan fails.
        ik: IK settings.
    """

    pregrasp: float = 0.08
    lift: float = 0.08
    retreat: float = 0.08
    step: float = 0.01
    step_rot_deg: float = 5.0
    open_margin: float = 0.02
    squeeze: float = 0.006
    hover_z: float = 0.3
    carry_clearance: float = 0.04
    over_the_top: bool = True
    via_tries: int = 60
    follow_clearance: float = 0.02
    free_pos_tol: float = 0.03
    free_rot_tol_deg: float = 10.0
    insert_pos_tol: float = 0.003
    insert_rot_tol_deg: float = 2.0
    grasp_postures: int = 3
    ik: ArmIKSettings = field(default_factory=ArmIKSettings)


PHASES = ("home", "pregrasp", "approach", "close", "lift", "carry", "insert", "release", "retreat")
FREE_PHASES = ("pregrasp", "carry", "retreat")


@dataclass
class ArmPlan:
    """Result of ``plan_pick_and_place``.

    Attributes:
        ok: every waypoint was solved within tolerance.
        reason: why not (names the failing waypoint and phase), else ``""``.
        q: ``(N, 7)`` joint waypoints [rad] (the solved prefix when not ok).
        T_wg: ``(N, 4, 4)`` the TCP targets.
        gripper: ``(N,)`` gripper control held while moving to / dwelling at each waypoint.
        phase: ``(N,)`` index into ``PHASES``.
        grasp_index: waypoint at which the gripper closes.
        release_index: waypoint at which it opens.
        ik_seconds: ``(N,)`` solve time per waypoint [s].
        pos_err: ``(N,)`` residual position error [m].
        rot_err_deg: ``(N,)`` residual rotation error [deg].
    """

    ok: bool
    reason: str
    q: np.ndarray
    T_wg: np.ndarray
    gripper: np.ndarray
    phase: np.ndarray
    grasp_index: int
    release_index: int
    ik_seconds: np.ndarray
    pos_err: np.ndarray
    rot_err_deg: np.ndarray



def cartesian_targets(
    T_wo_start: np.ndarray, insertion: np.ndarray, T_og: np.ndarray, settings: PlanSettings = PlanSettings(),
    carry_z: float | None = None,
) -> tuple[list[np.ndarray], list[int]]:
    """TCP targets and their phases for the whole pick-and-place (home excluded).

    With ``carry_z`` [m] the carry goes over the top: up to that TCP height, across, and
    down to the start of the insertion, instead of straight from the lift pose.
    """
    st = settings
    back = make_T(t=[0, 0, -st.pregrasp])
    T_grasp = T_wo_start @ T_og
    T_pre = T_grasp @ back
    T_lift = make_T(t=[0, 0, st.lift]) @ T_grasp
    T_in0 = insertion[0] @ T_og
    T_goal = insertion[-1] @ T_og
    T_ret = T_goal @ make_T(t=[0, 0, -st.retreat])
    # From home the arm first goes to a hover pose above the pre-grasp, so that the
    # differential IK is not dragged through the anchor on the way.
    T_hover = T_pre.copy()
    T_hover[2, 3] = max(T_pre[2, 3], st.hover_z)
    tg: list[np.ndarray] = [T_hover] if T_hover[2, 3] > T_pre[2, 3] + 1e-6 else []
    tg += interpolate_poses(T_hover, T_pre, 4 * st.step, 4 * st.step_rot_deg) if tg else [T_pre]
    ph = [PHASES.index("pregrasp")] * len(tg)

    def add(poses, name):
        tg.extend(poses)
        ph.extend([PHASES.index(name)] * len(poses))

    add(interpolate_poses(T_pre, T_grasp, st.step, st.step_rot_deg), "approach")
    add([T_grasp], "close")
    add(interpolate_poses(T_grasp, T_lift, st.step, st.step_rot_deg), "lift")
    if carry_z is not None and carry_z > max(T_lift[2, 3], T_in0[2, 3]):
        T_up, T_over = T_lift.copy(), T_in0.copy()
        T_up[2, 3] = T_over[2, 3] = carry_z
        legs = [T_lift, T_up, T_over, T_in0]
    else:
        legs = [T_lift, T_in0]
    for Ta, Tb in itertools.pairwise(legs):
        add(interpolate_poses(Ta, Tb, st.step, st.step_rot_deg), "carry")
    if len(insertion) > 1:
        add(resample_path(np.stack([T @ T_og for T in insertion]), st.step, st.step_rot_deg), "insert")
    add([T_goal], "release")
    add(interpolate_poses(T_goal, T_ret, st.step, st.step_rot_deg), "retreat")
    return tg, ph
