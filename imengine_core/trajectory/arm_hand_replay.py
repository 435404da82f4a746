"""Replay of an arm-hand rollout in MuJoCo: the arm's position actuators track the timed trajectory and
the hand's position servos are driven through the approach pre-shape, ``q_pre`` at the pre-grasp, a ramp
to ``q_post`` (close), hold, lift, hold.

Reported: the object's lift height, and whether the approach disturbed it before the fingers closed
(object moved more than ``disturb_pos_tol`` / ``disturb_rot_tol_deg`` by the time the close starts).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from ..geometry.se3 import make_T, pos_quat_from_T, pose_error_rotvec
from .arm_hand_plan import ArmHandPlan, HandGrasp
from .arm_hand_scene import ArmHandScene
from .arm_hand_settings import ArmHandSettings
from .timing import TimedTrajectory

_DEFAULT_SETTINGS = ArmHandSettings()  # frozen: one instance serves every call


@dataclass
class ArmHandReplay:
    """The executed rollout, sampled at the trajectory's times.

    Attributes:
        t: ``(T,)`` [s].
        q: ``(T, 7)`` measured arm joints [rad]; qd: ``(T, 7)`` [rad/s].
        hand_q: ``(T, nq)`` measured hand joints [rad].
        action: ``(T, 7 + na)`` commanded arm joints and hand servo targets [rad].
        ee_pose: ``(T, 7)`` palm position [m] + quaternion (w, x, y, z).
        object_pose: ``(T, 7)`` object position [m] + quaternion (w, x, y, z).
        closure: ``(T,)`` hand closing fraction (0 at ``q_pre`` or before, 1 at ``q_post``).
        lift_height: object rise at the end [m].
        disturbed: the object moved beyond tolerance before the close started.
        disturbance_m, disturbance_deg: its motion by then [m], [deg].
        first_contact_s: time of the first hand-object contact [s] (``inf`` if none).
        arm_object_contact: an arm link touched the object.
        wall_seconds: replay wall time [s].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    hand_q: np.ndarray
    action: np.ndarray
    ee_pose: np.ndarray
    object_pose: np.ndarray
    closure: np.ndarray
    lift_height: float
    disturbed: bool
    disturbance_m: float
    disturbance_deg: float
    first_contact_s: float
    arm_object_contact: bool
    wall_seconds: float


def hand_schedule(t: np.ndarray | float, t_grasp: float, q_app: np.ndarray, grasp: HandGrasp,
                  settings: ArmHandSettings) -> tuple[np.ndarray, np.ndarray]:
    """Hand joint targets ``(..., nq)`` and closing fraction ``(...)`` at times ``t`` [s].

    Before ``t_grasp`` (the pre-grasp reached): the approach pre-shape; then ``preshape_s`` to
    ``q_pre``, then a ``close_s`` ramp to ``q_post``, held afterwards.
    """
    st = settings
    t = np.asarray(t, float)
    s_pre = np.clip((t - t_grasp) / st.preshape_s, 0.0, 1.0)[..., None]
    s_close = np.clip((t - t_grasp - st.preshape_s) / st.close_s, 0.0, 1.0)
    q = q_app + s_pre * (grasp.q_pre - q_app) + s_close[..., None] * (grasp.q_post - grasp.q_pre)
    return q, s_close


def replay_arm_hand(sc: ArmHandScene, plan: ArmHandPlan, traj: TimedTrajectory, grasp: HandGrasp,
                    T_wo: np.ndarray, settings: ArmHandSettings = _DEFAULT_SETTINGS) -> ArmHandReplay:
    """Executes ``traj`` (arm) and the hand schedule in a fresh ``MjData`` of ``sc``.

    The arm's position actuators track ``traj`` linearly interpolated to the physics step; the
    hand's servos follow ``hand_schedule``. The object starts at rest at ``T_wo``.
    """
    st = settings
    t_wall = time.perf_counter()
    m = sc.model
    d = mujoco.MjData(m)
    T_wo = np.asarray(T_wo, float)
    sc.set_state(d, traj.q[0], plan.q_approach, T_wo)
    z0 = float(d.xpos[sc.obj_body][2])
    t_grasp = float(traj.waypoint_times[plan.grasp_index])
    t_close = t_grasp + st.preshape_s
    hand_g = np.zeros(m.ngeom, bool)
    hand_g[sc.geoms["hand"]] = True
    arm_g = np.zeros(m.ngeom, bool)
    arm_g[sc.geoms["arm"]] = True
    obj_g = np.zeros(m.ngeom, bool)
    obj_g[sc.geoms["object"]] = True
    h = m.opt.timestep
    T = len(traj.t)
    na = len(sc.hand_act)
    rec = {k: np.zeros(s) for k, s in (("q", (T, 7)), ("qd", (T, 7)), ("hand_q", (T, sc.hand.nq)),
                                       ("action", (T, 7 + na)), ("ee", (T, 7)), ("obj", (T, 7)), ("c", (T,)))}
    first_contact, arm_touch = np.inf, False
    T_at_close = None
    for k in range(T):
        while d.time < traj.t[k] - 1e-9:
            tn = d.time + h
            j = min(int(np.searchsorted(traj.t, tn)), T - 1)
            j0 = max(j - 1, 0)
            span = traj.t[j] - traj.t[j0]
            s = 1.0 if span <= 0 else float(np.clip((tn - traj.t[j0]) / span, 0, 1))
            d.ctrl[sc.arm_act] = (1 - s) * traj.q[j0] + s * traj.q[j]
            qh, _ = hand_schedule(tn, t_grasp, plan.q_approach, grasp, st)
            d.ctrl[sc.hand_act] = sc.hand_ctrl(qh)
            mujoco.mj_step(m, d)
            if T_at_close is None and d.time >= t_close:
                T_at_close = make_T(d.xmat[sc.obj_body].reshape(3, 3), d.xpos[sc.obj_body])
            for c in d.contact[:d.ncon]:
                g1, g2 = c.geom1, c.geom2
                if c.dist > 0 or not (obj_g[g1] or obj_g[g2]):
                    continue
                if hand_g[g1] or hand_g[g2]:
                    first_contact = min(first_contact, float(d.time))
                if arm_g[g1] or arm_g[g2]:
                    arm_touch = True
        _, closure = hand_schedule(float(d.time), t_grasp, plan.q_approach, grasp, st)
        rec["q"][k] = d.qpos[sc.arm_qadr]
        rec["qd"][k] = d.qvel[sc.arm_dofadr]
        rec["hand_q"][k] = d.qpos[sc.hand_qadr]
        rec["action"][k, :7] = d.ctrl[sc.arm_act]
        rec["action"][k, 7:] = d.ctrl[sc.hand_act]
        rec["ee"][k] = pos_quat_from_T(sc.palm_pose(d))
        rec["obj"][k] = d.qpos[sc.obj_qadr:sc.obj_qadr + 7]
        rec["c"][k] = float(closure)
    if T_at_close is None:  # the trajectory ended before the close (a truncated plan)
        T_at_close = make_T(d.xmat[sc.obj_body].reshape(3, 3), d.xpos[sc.obj_body])
    dp, dr = pose_error_rotvec(T_at_close, T_wo)
    disturbed = dp > st.disturb_pos_tol or dr > st.disturb_rot_tol_deg
    lift = float(d.xpos[sc.obj_body][2]) - z0
    return ArmHandReplay(traj.t.copy(), rec["q"], rec["qd"], rec["hand_q"], rec["action"], rec["ee"], rec["obj"],
                         rec["c"], lift, bool(disturbed), dp, dr, first_contact, arm_touch,
                         time.perf_counter() - t_wall)

