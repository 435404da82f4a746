"""Kinematic collision queries of xArm7 configurations, with or without the held object."""

from __future__ import annotations

import mujoco
import numpy as np

from ..geometry.se3 import quat_wxyz_from_R
from .arm_scene import PREFIX, ArmScene


class ArmCollisionChecker:
    """Kinematic collision queries of arm configurations (no dynamics).

    The robot's geoms (and, while holding, the carried object placed at
    ``T_wg(q) @ inv(T_og)``) are checked against the table, wall and fixed objects
    with ``mj_collision``; contacts deeper than ``tolerance`` [m] are collisions.
    """

    def __init__(self, arm: ArmScene, target: str = "target", tolerance: float = 0.002):
        m = arm.model
        self.arm, self.m, self.d, self.tol = arm, m, mujoco.MjData(m), tolerance
        self.T_rest: np.ndarray | None = None
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(m.nbody)]
        robot_body = np.array([n.startswith(PREFIX) for n in names])
        self.is_robot = robot_body[m.geom_bodyid]
        sc = arm.scene
        self.is_target = sc.geom_object_id == sc.object_ids.get(target, -1)
        self.is_env = ~self.is_robot & ~self.is_target
        self.bid = sc.body_id(target)
        self.qadr = int(m.jnt_qposadr[m.body_jntadr[self.bid]])
        self.d.qpos[:] = arm.scene.data.qpos

    def object_clearance(self, T_wo: np.ndarray, cap: float = 0.1) -> float:
        """Smallest distance [m] (capped at ``cap``) between the object at ``T_wo`` and the environment."""
        m, d = self.m, self.d
        self.place_object(T_wo)
        mujoco.mj_kinematics(m, d)
        col = (m.geom_contype | m.geom_conaffinity) > 0
        best = cap
        for g in np.flatnonzero(self.is_target & col):
            for e in np.flatnonzero(self.is_env & col):
                best = min(best, mujoco.mj_geomDistance(m, d, int(g), int(e), cap, None))
        return float(best)

    def place_object(self, T_wo: np.ndarray) -> None:
        self.d.qpos[self.qadr:self.qadr + 3] = T_wo[:3, 3]
        self.d.qpos[self.qadr + 3:self.qadr + 7] = quat_wxyz_from_R(T_wo[:3, :3])

    def rest_object(self, T_wo: np.ndarray) -> None:
        """Places the object at ``T_wo`` (its start pose), where it is an obstacle while not held."""
        self.T_rest = np.asarray(T_wo, float).copy()
        self.place_object(self.T_rest)

    def collides(self, q: np.ndarray, T_og: np.ndarray | None = None) -> bool:
        """Whether configuration ``q`` collides; with ``T_og`` the object is held at that grasp, else it
        lies at the pose given to ``rest_object`` (if any) and the robot must not touch it either."""
        d, m = self.d, self.m
        d.qpos[self.arm.qadr] = q
        rest = T_og is None and self.T_rest is not None
        if T_og is not None:
            mujoco.mj_kinematics(m, d)
            self.place_object(self.arm.tcp_pose(d) @ np.linalg.inv(T_og))
        elif rest and self.T_rest is not None:
            self.place_object(self.T_rest)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return False
        c = d.contact[: d.ncon]
        g1, g2, deep = c.geom1, c.geom2, c.dist < -self.tol
        robot_env = (self.is_robot[g1] & self.is_env[g2]) | (self.is_robot[g2] & self.is_env[g1])
        bad = robot_env
        if T_og is not None:
            bad = bad | (self.is_target[g1] & self.is_env[g2]) | (self.is_target[g2] & self.is_env[g1])
        elif rest:
            # On the way to the pre-grasp the arm must not sweep through (and knock over) the object it is
            # about to grasp.
            bad = bad | (self.is_robot[g1] & self.is_target[g2]) | (self.is_robot[g2] & self.is_target[g1])
        return bool(np.any(deep & bad))

    def segment_collides(self, qa: np.ndarray, qb: np.ndarray, T_og: np.ndarray | None = None,
                         max_step: float = 0.02) -> bool:
        """Whether the straight joint-space segment ``qa -> qb`` collides (sampled every ``max_step`` [rad])."""
        n = max(1, int(np.ceil(np.abs(qb - qa).max() / max_step)))
        return any(self.collides(qa + s * (qb - qa), T_og) for s in np.linspace(0, 1, n + 1)[1:])


def start_posture(arm: ArmScene, T_wo_start: np.ndarray, target: str = "target",
                  yaws_deg: tuple = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)) -> np.ndarray | None:
    """``(7,)`` the robot's home posture turned about joint 1 by the first of ``yaws_deg`` [deg] at which
    it is collision-free (``ArmCollisionChecker``, the object resting at ``T_wo_start``), or ``None``.

    Around a rack every base that reaches the goal may have the home posture's gripper inside it, and an
    arm that starts there stays jammed for the whole replay.
    """
    check = ArmCollisionChecker(arm, target)
    check.rest_object(T_wo_start)
    lo, hi = arm.model.jnt_range[arm.robot_joint_ids[0]]
    for yaw in yaws_deg:
        q = arm.robot.home.copy()
        q[0] += np.radians(yaw)
        if lo <= q[0] <= hi and not check.collides(q):
            return q
    return None

