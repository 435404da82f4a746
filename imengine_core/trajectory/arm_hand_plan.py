"""Arm waypoints that bring the ShadowHand from home to a validated grasp and lift it.

mink differential IK (``ik``) of the palm frame along home -> stand-off -> pre-grasp ``T_wr``
-> straight lift, chain-seeded, under joint limits (``mink.ConfigurationLimit``), a cap on each
iteration's joint step (``mink.VelocityLimit``) and collision avoidance
(``mink.CollisionAvoidanceLimit``): arm links against table and object everywhere; the whole hand
against table and object on the way to the stand-off; forearm and wrist against the table on the
final approach (the pre-grasp is by construction within millimetres of the object); only the arm
joints move. The back-off direction, stand-off distance and finger pre-shape come from
``hand_approach`` when given.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from ..geometry.se3 import make_T
from ..robots.shadow_hand import ShadowHand
from .arm_hand_scene import ARM_HAND_HOME, ArmHandScene
from .arm_hand_settings import ArmHandSettings
from .hand_approach import HandApproach, standoff_direction
from .ik import IKSolver
from .interpolation import interpolate_poses

PHASES = ("home", "free", "approach", "grasp", "lift")

_DEFAULT_SETTINGS = ArmHandSettings()  # frozen: one instance serves every call


@dataclass(frozen=True)
class HandGrasp:
    """A validated floating-hand grasp.

    Attributes:
        T_wr: ``(4, 4)`` wrist (palm) frame of the pre-grasp in the world (``ShadowHand`` frame ``r``).
        q_pre: ``(nq,)`` pre-grasp hand joints [rad].
        q_post: ``(nq,)`` closed hand joints [rad].
    """

    T_wr: np.ndarray
    q_pre: np.ndarray
    q_post: np.ndarray

    @classmethod
    def from_rollout(cls, rollout) -> HandGrasp:
        """From a ``physics.grasp_search.Rollout`` (or anything with ``T_wr``, ``q_pre``, ``q_post``)."""
        return cls(np.asarray(rollout.T_wr, float), np.asarray(rollout.q_pre, float),
                   np.asarray(rollout.q_post, float))


@dataclass
class ArmHandPlan:
    """Joint waypoints of the arm.

    Attributes:
        ok: every waypoint solved within tolerance.
        reason: why not (names the waypoint and phase), else ``""``.
        q: ``(N, 7)`` arm waypoints [rad] (the solved prefix when not ok).
        T_wr: ``(N, 4, 4)`` palm targets.
        phase: ``(N,)`` index into ``PHASES``.
        grasp_index: the pre-grasp waypoint (fingers pre-shape, close and hold there).
        q_approach: ``(nq,)`` the hand's opened pre-shape while approaching [rad].
        pos_err: ``(N,)`` [m]; rot_err_deg: ``(N,)`` [deg] residuals.
    """

    ok: bool
    reason: str
    q: np.ndarray
    T_wr: np.ndarray
    phase: np.ndarray
    grasp_index: int
    q_approach: np.ndarray
    pos_err: np.ndarray
    rot_err_deg: np.ndarray


def arm_hand_ik(sc: ArmHandScene, settings: ArmHandSettings = _DEFAULT_SETTINGS) -> IKSolver:
    """IK of the palm site; only the arm joints move. Its collision limits, by name (``solve``'s ``limits``):

    ``free``: arm links and the whole hand against table and object; ``approach``: arm links
    against table and object, forearm/wrist against the table; ``lift``: arm links and forearm
    against the table (the object is held).
    """
    m = sc.model
    g = sc.geoms
    env = g["table"] + g["object"]

    def cal(pairs, dmin):
        pairs = [(a, b) for a, b in pairs if a and b]
        return mink.CollisionAvoidanceLimit(m, pairs, minimum_distance_from_collisions=dmin,
                                            collision_detection_distance=settings.detection_distance)

    # Small steps: the collision limit is a linearisation at the closest points, and a large joint
    # step swings a capsule's far end through the table.
    vmax = settings.max_step / settings.ik.dt
    cfg_lim = [mink.ConfigurationLimit(m),
               mink.VelocityLimit(m, {m.joint(j).name: vmax for j in range(m.njnt)
                                      if m.jnt_dofadr[j] in set(sc.arm_dofadr.tolist())})]
    limits = {
        "free": [*cfg_lim, cal([(g["arm"], env)], settings.arm_min_distance),
                 cal([(g["hand"], env)], settings.hand_min_distance)],
        # Near the object the arm may come closer to the table: a low grasp holds the flange only a
        # few cm above it.
        "approach": [*cfg_lim, cal([(g["arm"], g["object"])], settings.arm_min_distance),
                     cal([(g["arm"], g["table"]), (g["forearm"], g["table"])], settings.arm_table_min_distance)],
        "lift": [*cfg_lim, cal([(g["arm"], g["table"]), (g["forearm"], g["table"])],
                               settings.arm_table_min_distance)],
    }
    return IKSolver(m, m.site(sc.palm_site).name, sc.arm_qadr, sc.arm_dofadr, sc.scene.data.qpos, limits,
                    settings.ik)


def approach_preshape(hand: ShadowHand, q_pre: np.ndarray, opening: float) -> np.ndarray:
    """``q_pre`` opened by ``opening`` [rad] against each joint's closing direction (clipped, coupled)."""
    return hand.couple(np.asarray(q_pre, float) - opening * hand.closing_dir)


def standoff_pose(T_wr: np.ndarray, distance: float, direction: np.ndarray | None = None) -> np.ndarray:
    """The palm ``distance`` [m] back from ``T_wr`` along ``direction`` (unit, world), by default
    its normal's back-off (``hand_approach.standoff_direction``: palm frame +y, never downwards)."""
    back = standoff_direction(T_wr) if direction is None else np.asarray(direction, float)
    out = np.array(T_wr, float)
    out[:3, 3] += distance * back
    return out


def plan_arm_hand(sc: ArmHandScene, grasp: HandGrasp, settings: ArmHandSettings = _DEFAULT_SETTINGS,
                  q_home: np.ndarray | None = None, approach: HandApproach | None = None) -> ArmHandPlan:
    """Arm waypoints home -> stand-off -> pre-grasp ``grasp.T_wr`` -> lift (see the module docstring).

    ``approach`` gives the back-off direction of the stand-off and the fingers' shape on the way
    in (``hand_approach``); without it: the palm normal, every finger opened by ``preshape_open``.
    """
    st = settings
    q0 = ARM_HAND_HOME if q_home is None else np.asarray(q_home, float)
    ik = arm_hand_ik(sc, st)
    d = mujoco.MjData(sc.model)
    if approach is None:
        q_app, direction = approach_preshape(sc.hand, grasp.q_pre, st.preshape_open), None
    else:
        q_app, direction = np.asarray(approach.q_approach, float), approach.direction
    sc.set_state(d, q0, q_app)
    T_home = sc.palm_pose(d)
    T_pre = np.asarray(grasp.T_wr, float)
    T_stand = standoff_pose(T_pre, st.standoff if approach is None else approach.standoff, direction)
    T_top = T_pre.copy()
    T_top[2, 3] += st.lift
    T_hover = T_stand.copy()
    T_hover[2, 3] += st.hover
    # Straight to the stand-off; if that stalls (an obstacle between), through a hover pose above it.
    for via in ([], [T_hover]):
        targets = _waypoints(st, T_home, [*via, T_stand], T_stand, T_pre, T_top)
        out = _solve_waypoints(sc, ik, targets, q0, T_home, q_app, grasp.q_post)
        if out.ok or PHASES[out.phase[-1]] not in ("home", "free") or st.hover <= 0:
            break
    return out


def _waypoints(st: ArmHandSettings, T_home: np.ndarray, free_targets: list[np.ndarray], T_stand: np.ndarray,
               T_pre: np.ndarray, T_top: np.ndarray) -> list[tuple[np.ndarray, str, float, float]]:
    """``(T_wr, phase, pos_tol, rot_tol_deg)`` of every waypoint: through the free-space targets, the
    approach from the stand-off to the pre-grasp, and the lift to ``T_top``."""
    legs, T_prev = [], T_home
    for T_free in free_targets:
        legs += [(p, "free", st.free_pos_tol, st.free_rot_tol_deg)
                 for p in interpolate_poses(T_prev, T_free, st.free_step, st.free_step_rot_deg)]
        T_prev = T_free
    # The stand-off and the approach need not be exact (the free tolerance; twice the pre-grasp's):
    # only the pre-grasp is the validated state.
    legs += [(p, "approach", 2 * st.pos_tol, 2 * st.rot_tol_deg)
             for p in interpolate_poses(T_stand, T_pre, st.step, st.step_rot_deg)]
    legs[-1] = (legs[-1][0], "grasp", st.pos_tol, st.rot_tol_deg)
    n_lift = max(1, st.lift_waypoints)
    legs += [(make_T(T_pre[:3, :3], (1 - s) * T_pre[:3, 3] + s * T_top[:3, 3]), "lift", st.pos_tol, st.rot_tol_deg)
             for s in np.arange(1, n_lift + 1) / n_lift]
    return legs


def _solve_waypoints(sc: ArmHandScene, ik: IKSolver, targets: list, q0: np.ndarray, T_home: np.ndarray,
                     q_app: np.ndarray, q_post: np.ndarray) -> ArmHandPlan:
    """Chain-seeded IK through ``targets`` (``_waypoints``), the hand at ``q_app`` (``q_post`` in the lift);
    stops at the first waypoint not reached."""
    qs, Ts, ph, pe, re = [q0], [T_home], [0], [0.0], [0.0]
    q, reason = q0, ""
    for T, p, ptol, rtol in targets:
        ik.hold(sc.hand_qadr, q_post if p == "lift" else q_app)
        res = ik.solve(T, q, ptol, rtol, limits="approach" if p == "grasp" else p)
        if not res.ok:
            reason = f"IK failed at waypoint {len(qs)} ({p}): {res.reason}"
            break
        q = res.q
        qs.append(q)
        Ts.append(T)
        ph.append(PHASES.index(p))
        pe.append(res.pos_err)
        re.append(res.rot_err_deg)
    ph_arr = np.array(ph)
    gi = int(np.flatnonzero(ph_arr == PHASES.index("grasp"))[0]) if np.any(ph_arr == PHASES.index("grasp")) else -1
    return ArmHandPlan(not reason, reason, np.stack(qs), np.stack(Ts), ph_arr, gi, q_app, np.array(pe), np.array(re))
