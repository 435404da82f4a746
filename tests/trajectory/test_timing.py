"""Ruckig time parameterisation: limits respected, waypoints hit."""

import numpy as np
import pytest

from imengine_core.errors import ImEngineError
from imengine_core.trajectory.timing import time_parameterize


@pytest.fixture(scope="module")
def traj():
    rng = np.random.default_rng(3)
    W = np.cumsum(rng.uniform(-0.6, 0.6, (6, 7)), axis=0)
    W[3] = W[2]  # a dwell-only waypoint
    vmax, amax, jmax = np.full(7, 1.5), np.full(7, 4.0), np.full(7, 60.0)
    dwell = np.array([0, 0, 0, 0.4, 0, 0.2])
    return W, vmax, amax, jmax, dwell, time_parameterize(W, vmax, amax, jmax, dt=0.005, dwell=dwell)


def test_limits_are_respected(traj):
    _, vmax, amax, _, _, tr = traj
    assert np.all(np.abs(tr.qd) <= vmax * (1 + 1e-6))
    assert np.all(np.abs(tr.qdd) <= amax * (1 + 1e-6))
    # Finite differences agree with Ruckig's reported velocities (nothing is hidden between samples).
    fd = np.diff(tr.q, axis=0) / np.diff(tr.t)[:, None]
    assert np.all(np.abs(fd) <= vmax * 1.01)
    # Some joint actually saturates a limit: the trajectory is time-optimal, not just slow.
    assert np.abs(tr.qd).max() > 0.95 * vmax.max() or np.abs(tr.qdd).max() > 0.95 * amax.max()


def test_waypoints_are_hit_and_dwells_hold(traj):
    W, vmax, _, _, _, tr = traj
    for i, tw in enumerate(tr.waypoint_times):
        k = int(np.argmin(np.abs(tr.t - tw)))
        assert abs(tr.t[k] - tw) <= 0.005
        np.testing.assert_allclose(tr.q[k], W[i], atol=vmax.max() * 0.005 + 1e-9)
    np.testing.assert_allclose(tr.q[-1], W[-1], atol=1e-9)
    hold = (tr.t > tr.waypoint_times[3] + 1e-6) & (tr.t < tr.waypoint_times[3] + 0.4 - 1e-6)
    assert hold.sum() > 50 and np.allclose(tr.q[hold], W[3])
    assert tr.duration == pytest.approx(tr.waypoint_times[-1] + 0.2)


def test_phase_synchronised_segments_stay_on_the_joint_space_line(traj):
    W, _, _, _, _, tr = traj
    seg = (tr.waypoint_index == 1) & (tr.t <= tr.waypoint_times[1])
    d = W[1] - W[0]
    s = (tr.q[seg] - W[0]) @ d / (d @ d)
    np.testing.assert_allclose(tr.q[seg], W[0] + s[:, None] * d, atol=1e-9)


def test_bad_input_is_rejected():
    with pytest.raises(ImEngineError, match="max_velocity"):
        time_parameterize(np.zeros((2, 3)), [0, 1, 1], 1, 1)
    with pytest.raises(ImEngineError, match="dwell"):
        time_parameterize(np.zeros((2, 3)), 1, 1, 1, dwell=np.zeros(3))
