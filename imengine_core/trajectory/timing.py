"""Time parameterisation of joint waypoints with Ruckig (jerk-limited, offline).

Each pair of consecutive waypoints is one offline Ruckig trajectory from rest to
rest with phase synchronisation, so every joint moves along the straight joint-space
segment between the two waypoints and the trajectory passes exactly through every
waypoint. Ruckig's ``intermediate_positions`` is never used: in the community build
it is computed by a remote service. Stopping at each waypoint is slower than a
blended trajectory; with waypoints about 1 cm apart the path stays on the IK
solution, which is what the data needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

from ..errors import ImEngineError


@dataclass
class TimedTrajectory:
    """A sampled joint trajectory.

    Attributes:
        t: ``(T,)`` sample times [s], ``t[0] = 0``.
        q: ``(T, n)`` joint positions [rad].
        qd: ``(T, n)`` joint velocities [rad/s].
        qdd: ``(T, n)`` joint accelerations [rad/s^2].
        waypoint_times: ``(N,)`` time at which each waypoint is reached [s].
        waypoint_index: ``(T,)`` the waypoint each sample moves towards (or dwells at).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    waypoint_times: np.ndarray
    waypoint_index: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1])


def time_parameterize(
    waypoints: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray,
    dt: float = 0.01, dwell: np.ndarray | None = None,
) -> TimedTrajectory:
    """Jerk-limited rest-to-rest motion through ``waypoints``, sampled every ``dt``.

    Args:
        waypoints: ``(N, n)`` joint positions [rad]; ``N >= 1``.
        max_velocity: ``(n,)`` [rad/s].
        max_acceleration: ``(n,)`` [rad/s^2].
        max_jerk: ``(n,)`` [rad/s^3].
        dt: sampling period [s].
        dwell: optional ``(N,)`` time to stay at each waypoint after reaching it [s]
            (e.g. while the gripper closes).

    Returns:
        The sampled trajectory; the last sample is exactly the last waypoint.

    Raises:
        ImEngineError: bad shapes or limits, or Ruckig failing on a segment.
    """
    W = np.asarray(waypoints, float)
    if W.ndim != 2 or len(W) < 1:
        raise ImEngineError(f"waypoints must be (N, n) with N >= 1, got {W.shape}")
    N, n = W.shape
    lim = [np.broadcast_to(np.asarray(x, float), (n,)) for x in (max_velocity, max_acceleration, max_jerk)]
    for name, x in zip(("max_velocity", "max_acceleration", "max_jerk"), lim, strict=True):
        if not np.all(x > 0):
            raise ImEngineError(f"{name} must be positive, got {x}")
    dwell = np.zeros(N) if dwell is None else np.asarray(dwell, float)
    if dwell.shape != (N,) or np.any(dwell < 0):
        raise ImEngineError(f"dwell must be (N,) = ({N},) non-negative, got {dwell.shape}")
    if dt <= 0:
        raise ImEngineError(f"dt must be positive, got {dt}")

    otg = Ruckig(n)
    segments: list[Trajectory | None] = [None]
    durations = [0.0]
    for i in range(1, N):
        if np.allclose(W[i], W[i - 1], atol=1e-9):
            segments.append(None)
            durations.append(0.0)
            continue
        inp = InputParameter(n)
        inp.current_position = W[i - 1].tolist()
        inp.current_velocity = [0.0] * n
        inp.current_acceleration = [0.0] * n
        inp.target_position = W[i].tolist()
        inp.target_velocity = [0.0] * n
        inp.target_acceleration = [0.0] * n
        inp.max_velocity = lim[0].tolist()
        inp.max_acceleration = lim[1].tolist()
        inp.max_jerk = lim[2].tolist()
        inp.synchronization = Synchronization.Phase
        traj = Trajectory(n)
        res = otg.calculate(inp, traj)
        if res not in (Result.Working, Result.Finished):
            raise ImEngineError(f"ruckig failed on segment {i - 1}->{i}: {res}")
        segments.append(traj)
        durations.append(float(traj.duration))
    # Timeline: [move to i][dwell at i] for i = 0..N-1 (move to 0 has zero length).
    move_start = np.zeros(N)
    reach = np.zeros(N)
    t = 0.0
    for i in range(N):
        move_start[i] = t
        t += durations[i]
        reach[i] = t
        t += dwell[i]
    total = t
    ts = np.arange(0.0, total, dt)
    ts = np.append(ts, total) if (len(ts) == 0 or total - ts[-1] > 1e-9) else ts
    # A sample belongs to the first waypoint whose move+dwell window has not ended.
    window_end = reach + dwell
    idx = np.minimum(np.searchsorted(window_end, ts - 1e-12, side="left"), N - 1)
    q = np.empty((len(ts), n))
    qd = np.zeros((len(ts), n))
    qdd = np.zeros((len(ts), n))
    for k, (tk, i) in enumerate(zip(ts, idx, strict=True)):
        tau = tk - move_start[i]
        seg = segments[i]
        if seg is None or tau >= durations[i]:
            q[k] = W[i]
            continue
        p, v, a = seg.at_time(max(tau, 0.0))
        q[k], qd[k], qdd[k] = p, v, a
    return TimedTrajectory(ts, q, qd, qdd, reach, idx.astype(np.int64))
