"""Replay of a timed joint trajectory in MuJoCo with the arm position-actuated.

The arm's position actuators track the Ruckig trajectory (linearly interpolated to
the physics step); the gripper closes on the object at the grasp waypoint and opens
at the release waypoint. Success: after the release, the retreat and a short settle,
the object rests within ``pos_tol`` / ``rot_tol_deg`` of the goal.

Deliberate simplification (``attach="weld"``, the default): while the gripper is
closed a weld between the last link and the object, created at the relative pose of
the moment both fingers touch it (no touch, no weld: a missed grasp fails), holds the
object, so the result does not hinge on tuning finger friction on capsule/box stand-in
geometry. ``attach="friction"`` replays with
the fingers' friction alone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from ..geometry.se3 import inv_T, make_T, pos_quat_from_T, pose_error_rotvec, quat_wxyz_from_R
from .arm_scene import ArmScene, set_arm
from .timing import TimedTrajectory


@dataclass(frozen=True)
class ReplaySettings:
    """Replay knobs.

    Attributes:
        settle: simulated time after the trajectory ends [s].
        pos_tol: success position tolerance [m].
        rot_tol_deg: success rotation tolerance [deg].
        attach: ``"weld"`` or ``"friction"`` (see the module docstring).
        weld_delay: time after reaching the grasp waypoint within which both fingers must touch the object
            [s]; the weld engages at that moment, before the closing jaws can squeeze a small or round
            object out of the grasp. When they do not, the object is not grasped (``require_contact``).
        require_contact: engage the weld only on contact of both fingers (False: also at ``weld_delay``
            without contact, which attaches objects the jaws missed).
        feed_forward: add the velocity feed-forward ``kv/kp * qd_ref`` to the position commands (without
            it the arm lagged its trajectory by up to 0.28 m at the TCP in fast free moves).
    """

    settle: float = 0.5
    pos_tol: float = 0.01
    rot_tol_deg: float = 5.0
    attach: str = "weld"
    weld_delay: float = 0.3
    require_contact: bool = True
    feed_forward: bool = True


@dataclass
class ReplayResult:
    """What the replay did, sampled at the trajectory's times.

    Attributes:
        ok: the object ended at the goal within tolerance.
        reason: why not, else ``""``.
        t: ``(T,)`` [s].
        q: ``(T, 7)`` measured arm joint positions [rad].
        qd: ``(T, 7)`` measured arm joint velocities [rad/s].
        action: ``(T, 8)`` commanded arm joint positions and gripper control.
        ee_pose: ``(T, 7)`` TCP position [m] + quaternion (w, x, y, z).
        object_pose: ``(T, 7)`` object position [m] + quaternion (w, x, y, z).
        gripper: ``(T,)`` measured jaw opening [m] (fallback model) or control value.
        final_pos_err: object's final distance to the goal [m].
        final_rot_err_deg: object's final rotation error [deg].
        arm_penetration: deepest contact between the robot and the table, wall or anchor over the
            recorded samples [m] (0 when they never touch).
        wall_seconds: replay wall-clock time [s].
        T_final: ``(4, 4)`` the object's pose after the settle.
        touching: names of what the settled object touches (``anchor``, ``table``, ``wall``, ``robot``).
        grasped: the weld engaged (``attach="weld"``).
    """

    ok: bool
    reason: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    action: np.ndarray
    ee_pose: np.ndarray
    object_pose: np.ndarray
    gripper: np.ndarray
    final_pos_err: float
    final_rot_err_deg: float
    wall_seconds: float
    arm_penetration: float = 0.0
    T_final: np.ndarray | None = None
    touching: frozenset[str] = frozenset()
    grasped: bool = True


def _set_weld(arm: ArmScene, d: mujoco.MjData, target_body: int) -> None:
    """Activates the grasp weld at the current relative pose of link7 and the object."""
    m = arm.model
    b1 = m.eq_obj1id[arm.weld]
    T1 = make_T(d.xmat[b1].reshape(3, 3), d.xpos[b1])
    T2 = make_T(d.xmat[target_body].reshape(3, 3), d.xpos[target_body])
    T_12 = inv_T(T1) @ T2
    m.eq_data[arm.weld, 0:3] = 0.0
    m.eq_data[arm.weld, 3:6] = T_12[:3, 3]
    m.eq_data[arm.weld, 6:10] = quat_wxyz_from_R(T_12[:3, :3])
    m.eq_data[arm.weld, 10] = 1.0
    d.eq_active[arm.weld] = 1


def _fingers_touch(m: mujoco.MjModel, d: mujoco.MjData, finger_bodies: list[int], body: int) -> bool:
    """Whether every finger body is in contact with ``body``."""
    touched = set()
    for c in d.contact[: d.ncon]:
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if b1 == body and b2 in finger_bodies:
            touched.add(b2)
        elif b2 == body and b1 in finger_bodies:
            touched.add(b1)
    return len(touched) == len(finger_bodies)


def _touching(arm: ArmScene, d: mujoco.MjData, body: int, is_robot: np.ndarray, tol: float = 1e-3) -> frozenset[str]:
    """What ``body`` touches in ``d``: scene objects by name, the arm as ``robot``."""
    m, sc = arm.model, arm.scene
    names = {v: k for k, v in sc.object_ids.items()}
    out = set()
    for c in d.contact[: d.ncon]:
        g1, g2 = (c.geom1, c.geom2) if m.geom_bodyid[c.geom1] == body else (c.geom2, c.geom1)
        if m.geom_bodyid[g1] != body or m.geom_bodyid[g2] == body or c.dist > tol:
            continue
        out.add("robot" if is_robot[m.geom_bodyid[g2]] else names.get(int(sc.geom_object_id[g2]), ""))
    return frozenset(out - {""})


def replay(
    arm: ArmScene, traj: TimedTrajectory, gripper: np.ndarray, grasp_index: int, release_index: int,
    T_goal: np.ndarray, T_wo_start: np.ndarray, target: str = "target",
    settings: ReplaySettings = ReplaySettings(), on_sample=None,
) -> ReplayResult:
    """Executes ``traj`` in a fresh ``MjData`` of ``arm`` and checks the object ends at ``T_goal``.

    Args:
        arm: the scene with the robot (``build_arm_scene``).
        traj: the timed joint trajectory (``time_parameterize`` of the plan's waypoints).
        gripper: ``(N,)`` gripper control per waypoint (``ArmPlan.gripper``).
        grasp_index: waypoint at which the gripper closes.
        release_index: waypoint at which it opens.
        T_goal: ``(4, 4)`` the object's goal pose.
        T_wo_start: ``(4, 4)`` the object's start pose.
        target: the object's name.
        settings: replay knobs.
        on_sample: optional ``f(k, data)`` called at every trajectory sample (e.g. to render frames).

    Returns:
        A ``ReplayResult`` with the recorded arrays.
    """
    st = settings
    if st.attach not in ("weld", "friction"):
        raise ValueError(f"attach must be 'weld' or 'friction', got {st.attach!r}")
    if st.attach == "weld" and arm.weld < 0:
        raise ValueError("attach='weld' needs an ArmScene built with weld_target")
    t_wall = time.perf_counter()
    m = arm.model
    d = mujoco.MjData(m)
    sc = arm.scene
    bid = sc.body_id(target)
    jadr = m.body_jntadr[bid]
    qadr = m.jnt_qposadr[jadr]
    d.qpos[qadr:qadr + 3] = T_wo_start[:3, 3]
    d.qpos[qadr + 3:qadr + 7] = quat_wxyz_from_R(T_wo_start[:3, :3])
    if arm.weld >= 0:
        d.eq_active[arm.weld] = 0
    set_arm(arm, d, traj.q[0], float(gripper[traj.waypoint_index[0]]))
    fingers = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, arm.name(j))
               for j in ("left_finger_joint", "right_finger_joint")]
    finger_qadr = [m.jnt_qposadr[j] for j in fingers if j >= 0]

    h = m.opt.timestep
    T = len(traj.t)
    kp = m.actuator_gainprm[arm.act, 0]
    lead = np.where(kp > 0, -m.actuator_biasprm[arm.act, 2] / np.maximum(kp, 1e-9), 0.0)
    rec_q, rec_qd = np.zeros((T, 7)), np.zeros((T, 7))
    rec_a, rec_ee, rec_obj, rec_g = np.zeros((T, 8)), np.zeros((T, 7)), np.zeros((T, 7)), np.zeros(T)
    t_close = traj.waypoint_times[grasp_index]
    t_grasp = t_close + st.weld_delay
    finger_bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, arm.name(b)) for b in arm.robot.finger_bodies]
    t_release = traj.waypoint_times[release_index]
    welded = grasped = released = False
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(m.nbody)]
    is_robot = np.array([n.startswith(arm.name("")) for n in names])
    pen = 0.0
    for k in range(T):
        # Step the physics up to sample k, commanding the interpolated trajectory.
        while d.time < traj.t[k] - 1e-9:
            tn = d.time + h
            j = min(np.searchsorted(traj.t, tn), T - 1)
            j0 = max(j - 1, 0)
            span = traj.t[j] - traj.t[j0]
            s = 1.0 if span <= 0 else np.clip((tn - traj.t[j0]) / span, 0, 1)
            # Velocity feed-forward: a position servo's damping (-kv qdot) lags a moving reference
            # by kv/kp * qdot; adding that to the command gives force kp (q_ref - q) + kv (qd_ref - qdot).
            qd_ref = (1 - s) * traj.qd[j0] + s * traj.qd[j]
            d.ctrl[arm.act] = (1 - s) * traj.q[j0] + s * traj.q[j] + (lead * qd_ref if st.feed_forward else 0.0)
            d.ctrl[arm.gripper_act] = gripper[traj.waypoint_index[j]]
            if st.attach == "weld":
                may_touch = tn <= t_grasp or not st.require_contact
                timed_out = not st.require_contact and t_grasp <= tn
                if not welded and not released and t_close <= tn < t_release and (
                        timed_out or (may_touch and _fingers_touch(m, d, finger_bodies, bid))):
                    _set_weld(arm, d, bid)
                    welded, grasped = True, True
                elif welded and tn >= t_release:
                    d.eq_active[arm.weld] = 0
                    welded, released = False, True
            mujoco.mj_step(m, d)
        rec_q[k] = d.qpos[arm.qadr]
        rec_qd[k] = d.qvel[arm.dofadr]
        rec_a[k, :7] = d.ctrl[arm.act]
        rec_a[k, 7] = d.ctrl[arm.gripper_act]
        rec_ee[k] = pos_quat_from_T(arm.tcp_pose(d))
        rec_obj[k] = np.concatenate([d.qpos[qadr:qadr + 3], d.qpos[qadr + 3:qadr + 7]])
        rec_g[k] = sum(d.qpos[a] for a in finger_qadr) if finger_qadr else d.ctrl[arm.gripper_act]
        for c in d.contact[: d.ncon]:
            r1, r2 = is_robot[m.geom_bodyid[c.geom1]], is_robot[m.geom_bodyid[c.geom2]]
            other = m.geom_bodyid[c.geom2] if r1 else m.geom_bodyid[c.geom1]
            if r1 != r2 and other != bid:
                pen = max(pen, -float(c.dist))
        if on_sample is not None:
            on_sample(k, d)
    if welded:
        d.eq_active[arm.weld] = 0
    t_end = d.time + st.settle
    while d.time < t_end:
        mujoco.mj_step(m, d)
    T_final = make_T(d.xmat[bid].reshape(3, 3), d.xpos[bid])
    mujoco.mj_forward(m, d)
    touch = _touching(arm, d, bid, is_robot)
    dp, dr = pose_error_rotvec(T_final, T_goal)
    ok = dp <= st.pos_tol and dr <= st.rot_tol_deg
    reason = "" if ok else f"object ended {dp * 1e3:.1f} mm / {dr:.1f} deg from the goal"
    if st.attach == "weld" and not grasped:
        ok = False
        reason = f"the fingers did not both touch the object within {st.weld_delay:.1f} s of closing; {reason}"
    return ReplayResult(ok, reason, traj.t.copy(), rec_q, rec_qd, rec_a, rec_ee, rec_obj, rec_g, dp, dr,
                        time.perf_counter() - t_wall, pen, T_final, touch,
                        grasped or st.attach != "weld")
