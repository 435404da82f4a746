"""Timing of an arm-hand plan with Ruckig, and the kinematic sweep of the timed path against the object.

Up to the pre-grasp the arm moves rest to rest through each waypoint (``timing.time_parameterize``, a
fraction ``speed`` of the xArm7's velocity/acceleration/jerk limits); the lift is one smooth motion
along its waypoints (``time_path``). Ruckig's ``intermediate_positions`` is never used.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..errors import ImEngineError
from .arm_hand_plan import ArmHandPlan
from .arm_hand_scene import ArmHandScene
from .arm_hand_settings import ArmHandSettings
from .timing import TimedTrajectory, time_parameterize

_DEFAULT_SETTINGS = ArmHandSettings()  # frozen: one instance serves every call


def time_path(Q: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray,
              dt: float, dwell_end: float = 0.0) -> TimedTrajectory:
    """One smooth rest-to-rest motion along the joint path through the waypoints ``Q (N, n)`` [rad].

    The path is a cubic spline ``q(s)`` through the waypoints at ``s = k / (N - 1)``; Ruckig times
    the path parameter ``s`` (one degree of freedom, jerk-limited) with bounds from the joint limits
    and the path's largest ``|dq/ds|``: ``v_s = min_j v_j / max|q_j'|``, likewise for acceleration and
    jerk; the bounds are halved until the sampled joint velocities and accelerations are within
    the limits. ``intermediate_positions`` is not used.
    """
    from ruckig import InputParameter, Result, Ruckig, Trajectory
    from scipy.interpolate import CubicSpline

    Q = np.asarray(Q, float)
    N = len(Q)
    if N < 2:
        raise ImEngineError(f"time_path needs at least 2 waypoints, got {N}")
    sk = np.linspace(0.0, 1.0, N)
    spl = CubicSpline(sk, Q, axis=0, bc_type="natural")
    ss = np.linspace(0.0, 1.0, 201)
    d1 = np.abs(spl(ss, 1)).max(axis=0) + 1e-9
    scale = 1.0
    for _ in range(12):
        lim = [scale * float(np.min(np.asarray(x, float) / d1)) for x in (max_velocity, max_acceleration, max_jerk)]
        inp = InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.0], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [lim[0]], [lim[1]], [lim[2]]
        traj = Trajectory(1)
        if Ruckig(1).calculate(inp, traj) not in (Result.Working, Result.Finished):
            raise ImEngineError("ruckig failed to time the lift path")
        dur = float(traj.duration)
        t = np.append(np.arange(0.0, dur, dt), dur)
        sv = np.array([traj.at_time(x) for x in t])[:, :, 0]  # (T, 3): s, s', s''
        s_, sd, sdd = np.clip(sv[:, 0], 0, 1), sv[:, 1], sv[:, 2]
        qd = spl(s_, 1) * sd[:, None]
        qdd = spl(s_, 2) * sd[:, None] ** 2 + spl(s_, 1) * sdd[:, None]
        if np.all(np.abs(qd) <= max_velocity) and np.all(np.abs(qdd) <= max_acceleration):
            break
        scale *= 0.5
    else:
        raise ImEngineError("time_path: could not meet the joint limits along the lift path")
    q = spl(s_)
    q[-1] = Q[-1]
    reach = np.interp(sk, s_, t)
    reach[0], reach[-1] = 0.0, dur
    idx = np.minimum(np.searchsorted(reach, t - 1e-12, side="left"), N - 1)
    if dwell_end > 0:
        extra = np.arange(dt, dwell_end + 1e-9, dt)
        t = np.concatenate([t, dur + extra])
        q = np.concatenate([q, np.repeat(Q[-1:], len(extra), 0)])
        qd = np.concatenate([qd, np.zeros((len(extra), Q.shape[1]))])
        qdd = np.concatenate([qdd, np.zeros((len(extra), Q.shape[1]))])
        idx = np.concatenate([idx, np.full(len(extra), N - 1)])
    return TimedTrajectory(t, q, qd, qdd, reach, idx.astype(np.int64))


def time_plan(sc: ArmHandScene, plan: ArmHandPlan, settings: ArmHandSettings = _DEFAULT_SETTINGS) -> TimedTrajectory:
    """Ruckig timing at ``speed`` times the arm's limits: rest to rest through the waypoints up to the
    pre-grasp (``timing.time_parameterize``; the hand's pre-shape, close and hold are the dwell
    there), then the lift as one smooth motion along its waypoints (``time_path``: stopping at each
    waypoint of the lift shakes a heavy object out of a grasp that holds in a steady lift), then the
    final hold."""
    st, r = settings, sc.robot
    v, acc, jerk = (st.speed * x for x in (r.velocity_limit, r.acceleration_limit, r.jerk_limit))
    gi = plan.grasp_index
    if gi < 0 or gi == len(plan.q) - 1:
        dwell = np.zeros(len(plan.q))
        dwell[-1] = st.final_hold_s
        return time_parameterize(plan.q, v, acc, jerk, dt=st.dt, dwell=dwell)
    dwell = np.zeros(gi + 1)
    dwell[gi] = st.preshape_s + st.close_s + st.hold_s
    a = time_parameterize(plan.q[:gi + 1], v, acc, jerk, dt=st.dt, dwell=dwell)
    v_lift, acc_lift, jerk_lift = (st.lift_speed * x for x in (r.velocity_limit, r.acceleration_limit, r.jerk_limit))
    b = time_path(plan.q[gi:], v_lift, acc_lift, jerk_lift, dt=st.dt, dwell_end=st.final_hold_s)
    t0 = a.duration
    return TimedTrajectory(
        np.concatenate([a.t, t0 + b.t[1:]]), np.concatenate([a.q, b.q[1:]]), np.concatenate([a.qd, b.qd[1:]]),
        np.concatenate([a.qdd, b.qdd[1:]]), np.concatenate([a.waypoint_times, t0 + b.waypoint_times[1:]]),
        np.concatenate([a.waypoint_index, gi + b.waypoint_index[1:]]).astype(np.int64))


def approach_penetration(sc: ArmHandScene, plan: ArmHandPlan, traj: TimedTrajectory,
                         T_wo: np.ndarray) -> tuple[float, float]:
    """Deepest penetration [m] of the arm or hand into the object along the timed path up to the
    pre-grasp (kinematics only, the fingers at the approach pre-shape), and its time [s].

    The IK keeps its clearances at the waypoints; between two of them the joints move on a
    straight line, which cuts through the object when the arm changes its configuration on the
    way (a large elbow turn between two free-space waypoints a few cm apart). Checked before the
    replay, such a plan is dropped for the next approach or base at the cost of a few hundred
    collision queries.
    """
    m = sc.model
    d = mujoco.MjData(m)
    sc.set_state(d, traj.q[0], plan.q_approach, T_wo)
    obj = np.zeros(m.ngeom, bool)
    obj[sc.geoms["object"]] = True
    mover = np.zeros(m.ngeom, bool)
    mover[sc.geoms["hand"] + sc.geoms["arm"]] = True
    t_grasp = float(traj.waypoint_times[plan.grasp_index]) if plan.grasp_index >= 0 else float(traj.t[-1])
    worst, when = 0.0, float("nan")
    for k in np.flatnonzero(traj.t <= t_grasp + 1e-9):
        d.qpos[sc.arm_qadr] = traj.q[k]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for c in d.contact[:d.ncon]:
            if c.dist < -worst and ((obj[c.geom1] and mover[c.geom2]) or (obj[c.geom2] and mover[c.geom1])):
                worst, when = -float(c.dist), float(traj.t[k])
    return worst, when
