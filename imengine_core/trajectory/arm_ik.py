"""IK of the gripper's TCP on the xArm7 (``ik.IKSolver``): its collision limits and its seeds.

Joint limits (``mink.ConfigurationLimit``) and collision avoidance between the arm/gripper and the
anchor, table and wall (``mink.CollisionAvoidanceLimit``); the grasped object itself is left out of
the collision pairs (its own path is the collision-free escape path).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace

import mink
import mujoco
import numpy as np

from ..geometry.se3 import transform_points
from .arm_scene import PREFIX, ArmScene
from .ik import IKSettings, IKSolver


@dataclass(frozen=True)
class ArmIKSettings:
    """The TCP IK's loop and collision limits.

    Attributes:
        loop: the IK loop (tolerances, iterations, step, damping).
        min_distance: closest allowed distance between arm links and environment [m] (the replayed arm lags
            its reference by a few mm).
        detection_distance: distance at which collision avoidance becomes active [m].
        collision: use the collision-avoidance limit.
        finger_min_distance: closest allowed distance between the fingers and the environment [m]. The
            grasp sampler keeps the open fingers only 1 mm clear of the anchor at the goal, so with the
            arm's ``min_distance`` the insertion would stall short of its tolerance.
        finger_collision: include the fingers in the collision limit (``set_opening`` places them at the
            grasp width; closed, they would sit inside the held object next to the anchor and stall the
            insertion short of the path).
    """

    loop: IKSettings = field(default_factory=IKSettings)
    min_distance: float = 0.005
    detection_distance: float = 0.03
    collision: bool = True
    finger_min_distance: float = 0.0
    finger_collision: bool = True


def arm_ik(arm: ArmScene, settings: ArmIKSettings = ArmIKSettings(), exclude: str | None = "target") -> IKSolver:
    """IK of the TCP of ``arm``; only the arm joints move; ``exclude`` (the held object) is no obstacle."""
    m = arm.model
    limits: list = [mink.ConfigurationLimit(m)]
    if settings.collision:
        env = arm.environment_geoms(exclude)
        if env:
            links = arm.arm_geoms(fingers=False)
            fingers = sorted(set(arm.arm_geoms()) - set(links)) if settings.finger_collision else []
            for geoms, dmin in ((links, settings.min_distance), (fingers, settings.finger_min_distance)):
                if geoms:
                    limits.append(mink.CollisionAvoidanceLimit(
                        m, [(geoms, env)], minimum_distance_from_collisions=dmin,
                        collision_detection_distance=settings.detection_distance,
                    ))
    return IKSolver(m, PREFIX + arm.robot.tcp_site, arm.qadr, arm.dofadr, arm.scene.data.qpos, limits,
                    settings.loop)


def set_opening(ik: IKSolver, arm: ArmScene, opening: float) -> None:
    """Holds the fingers ``opening`` [m] apart in the IK model (their collision geometry moves with it)."""
    m = arm.model
    for j in ("left_finger_joint", "right_finger_joint"):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, PREFIX + j)
        if jid >= 0:
            ik.hold(m.jnt_qposadr[jid], opening / 2)


def ik_seeds(arm: ArmScene, T_wg: np.ndarray, extra: Sequence[np.ndarray] = ()) -> list[np.ndarray]:
    """IK seeds for a far target: the ``extra`` ones, then the home posture turned to face the
    target (joint 1 at the target's bearing from the base), with the elbow more and less bent."""
    p_b = transform_points(np.linalg.inv(arm.T_wb), T_wg[:3, 3][None])[0]
    yaw = float(np.arctan2(p_b[1], p_b[0]))
    home = arm.robot.home
    out = [np.asarray(q, float) for q in extra]
    for d2, d4 in ((0.0, 0.0), (0.35, 0.35), (-0.2, -0.3), (0.6, 0.9)):
        q = home.copy()
        q[0] = yaw
        q[1] += d2
        q[3] += d4
        out.append(q)
    out.append(home.copy())
    return out


def goal_seeds(arm: ArmScene, ik: IKSolver, settings: ArmIKSettings, T_wg: np.ndarray, tol) -> Iterator[np.ndarray]:
    """``ik_seeds`` for ``T_wg``, then, for a solver with the collision limit (``settings``), the configurations
    that the IK without it reaches from each of them: from a seed whose straight way to a high goal by a wall
    runs into the wall or the anchor, the limit stalls the IK at the first contact, whereas the posture it
    then starts from is already on the far side."""
    seeds = ik_seeds(arm, T_wg)
    yield from seeds
    if not settings.collision:
        return
    free = arm_ik(arm, replace(settings, collision=False), exclude=None)
    free.q_full[:] = ik.q_full
    for s in seeds:
        r = free.solve(T_wg, s, *tol)
        if r.ok:
            yield r.q
