"""Collision-free joint paths of the xArm7 through free space (home -> pre-grasp, lift -> insertion start).

Straight in joint space when that is collision-free, else through a random via configuration,
else up to a TCP height over the fixed objects, across and down (Cartesian, chain-seeded IK).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..geometry.se3 import transform_points
from .arm_collision import ArmCollisionChecker
from .arm_plan import PlanSettings
from .arm_scene import ArmScene
from .ik import IKSolver, solve_chain
from .interpolation import interpolate_poses, joint_segment


class FreePath:
    """Free-space paths for one pick-and-place plan.

    Args:
        ik: the TCP IK (``arm_ik``), for the paths over the top.
        check: collision queries (the object resting at its start, or held).
        fk: ``q -> T_wg`` of the TCP.
        settings: plan settings (free-space IK tolerances, waypoint spacing, via tries).
    """

    def __init__(self, ik: IKSolver, check: ArmCollisionChecker, fk: Callable[[np.ndarray], np.ndarray],
                 settings: PlanSettings):
        self.ik, self.check, self.fk, self.st = ik, check, fk, settings

    def path(self, qa: np.ndarray, qb: np.ndarray, T_og: np.ndarray | None, z_over, max_step: float = 0.25):
        """Configurations from ``qa`` (excluded) to ``qb`` (included), the object held at ``T_og`` (or resting).

        Args:
            z_over: TCP height [m] of the path over the top, or several tried in turn (the first over which
                a collision-free path is found is used): the height that clears the fixed objects' tops is
                out of reach when the anchor hangs high on a wall, where passing just above the two ends is
                enough.
            max_step: largest joint step of the straight joint-space segments [rad].

        Returns:
            ``(configurations, reason)``; the reason is empty on success.
        """
        check = self.check
        if not check.segment_collides(qa, qb, T_og):
            return joint_segment(qa, qb, max_step), ""
        via = _random_via(check, qa, qb, T_og, self.st.via_tries)
        if via is not None:
            return joint_segment(qa, via, max_step) + joint_segment(via, qb, max_step), ""
        why = "no height to pass over"
        for z in np.atleast_1d(np.asarray(z_over, float)):
            path, why = self._over_the_top(qa, qb, T_og, float(z), max_step)
            if not why:
                return path, ""
        return [], why

    def _over_the_top(self, qa: np.ndarray, qb: np.ndarray, T_og: np.ndarray | None, z_over: float,
                      max_step: float):
        """``path`` up to TCP height ``z_over`` [m] (at least both ends' heights), across and down."""
        st, ik, check = self.st, self.ik, self.check
        Ta, Tb = self.fk(qa), self.fk(qb)
        z = max(z_over, Ta[2, 3], Tb[2, 3])
        Ta_up, Tb_up = Ta.copy(), Tb.copy()
        Ta_up[2, 3] = Tb_up[2, 3] = z
        tol = (st.free_pos_tol, st.free_rot_tol_deg)
        up, why = solve_chain(ik, qa, interpolate_poses(Ta, Ta_up, 4 * st.step, 4 * st.step_rot_deg), tol)
        if why:
            return [], f"up to {z:.2f} m: {why}"
        down_back, why = solve_chain(ik, qb, interpolate_poses(Tb, Tb_up, 4 * st.step, 4 * st.step_rot_deg), tol)
        if why:
            return [], f"down from {z:.2f} m: {why}"
        q_up_a = up[-1].q if up else qa
        q_up_b = down_back[-1].q if down_back else qb
        if check.segment_collides(q_up_a, q_up_b, T_og):
            across, why = solve_chain(ik, q_up_a, interpolate_poses(Ta_up, Tb_up, 4 * st.step, 4 * st.step_rot_deg),
                                      tol)
            if why:
                return [], f"across at {z:.2f} m: {why}"
            mid = [r.q for r in across]
            if check.segment_collides(mid[-1], q_up_b, T_og):
                return [], f"no collision-free path over the top at {z:.2f} m"
            mid += joint_segment(mid[-1], q_up_b, max_step)
        else:
            mid = joint_segment(q_up_a, q_up_b, max_step)
        down = [r.q for r in down_back[::-1][1:]] + [qb]
        return [r.q for r in up] + mid + down, ""


def over_heights(z_over: float, *floors: float, clearance: float) -> list[float]:
    """Heights [m] for ``FreePath.path``: ``z_over`` first, then ``clearance`` above the highest of ``floors``
    when that is lower."""
    low = max(floors) + clearance
    return [z_over] if low >= z_over else [z_over, low]


def over_the_top_height(arm: ArmScene, T_wo: np.ndarray, T_og: np.ndarray, target: str, clearance: float) -> float:
    """TCP height [m] at which the held ``target`` (grasped by ``T_og``, oriented as in ``T_wo``)
    clears the top of every fixed object by ``clearance`` [m]."""
    objs = {o.name: o for o in arm.scene.layout.objects}
    tops = [transform_points(o.T_wo, o.asset.mesh.vertices)[:, 2].max() for o in objs.values() if o.fixed]
    if not tops:
        return -np.inf
    low = transform_points(T_wo, objs[target].asset.mesh.vertices)[:, 2].min() - (T_wo @ T_og)[2, 3]
    return float(max(tops) + clearance - low)


def _random_via(check: ArmCollisionChecker, qa: np.ndarray, qb: np.ndarray, T_og: np.ndarray | None,
                tries: int, sigma: float = 0.6, seed: int = 0) -> np.ndarray | None:
    """A configuration near the joint-space midpoint from which both straight segments are
    collision-free (random perturbations of std ``sigma`` [rad], growing), or ``None``."""
    rng = np.random.default_rng(seed)
    m = check.m
    lo, hi = m.jnt_range[check.arm.robot_joint_ids].T
    mid = (qa + qb) / 2
    for k in range(tries):
        q = np.clip(mid + rng.normal(0, sigma * (1 + k / max(tries, 1)), len(qa)), lo, hi)
        if check.collides(q, T_og):
            continue
        if not check.segment_collides(qa, q, T_og) and not check.segment_collides(q, qb, T_og):
            return q
    return None
