"""Whether a grasp's gripper fits at the goal: the wall, and the side of the object that is up at the start.

A grasp from above at the start has the gripper on the object's up side at the goal; when that side
faces the wall or the anchor there, only a regrasp that turns the object over reaches the goal.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..geometry.se3 import transform_points
from ..sim.scene import SceneLayout
from .grasp_pose import GripperProxy


def gripper_clear_of_wall(layout: SceneLayout, T_wg: np.ndarray, opening: float, margin: float = 0.002,
                          proxy: GripperProxy | None = None) -> bool:
    """Whether the gripper proxy (jaws ``opening`` [m] apart) at TCP pose ``T_wg`` stays ``margin`` [m] in
    front of the scene's wall (always, without a wall).

    ``sample_grasps`` checks the proxy against the table and the anchor but not the wall: a grasp that holds
    an object hung on the wall from behind has the palm and wrist inside the wall at the goal.
    """
    if layout.wall is None:
        return True
    proxy = proxy or GripperProxy()
    return bool(transform_points(T_wg, proxy.points(opening))[:, 0].min() >= layout.wall.x + margin)


def up_face_towards_wall(layout: SceneLayout, T_start: np.ndarray, T_goal: np.ndarray, cos_min: float = 0.7) -> bool:
    """Whether the object's side that faces up at ``T_start`` faces the wall (-x) at ``T_goal``.

    Then a grasp from above at the start (the only kind a flat object lying on the table allows) has the
    gripper behind the object at the goal, inside the wall: only a regrasp that turns the object over would
    reach that goal.
    """
    if layout.wall is None:
        return False
    up_goal = T_goal[:3, :3] @ T_start[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return bool(-up_goal[0] >= cos_min)


def up_face_towards(layout: SceneLayout, T_start: np.ndarray, T_goal: np.ndarray, target: str = "target",
                    anchor: str = "anchor", reach: float = 0.25, radius: float = 0.06) -> bool:
    """Whether the object's side that faces up at ``T_start`` faces the anchor or the wall at ``T_goal``: part
    of the anchor's surface lies in the cylinder of ``radius`` [m] (about the palm's half width) that runs
    ``reach`` [m] (about the gripper's length from the TCP to the wrist's end) from the target's centre at
    the goal along that side's normal, or ``up_face_towards_wall``.

    A grasp from above at the start then has the gripper between the object and the anchor at the goal.
    """
    if up_face_towards_wall(layout, T_start, T_goal):
        return True
    objs = {o.name: o for o in layout.objects}
    if anchor not in objs:
        return False
    u = T_goal[:3, :3] @ T_start[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    tgt, anc = objs[target], objs[anchor]
    c = transform_points(T_goal, tgt.asset.mesh.bounds.mean(axis=0)[None])[0]
    pts, _ = trimesh.sample.sample_surface_even(anc.asset.mesh, 4000, seed=0)
    d = transform_points(anc.T_wo, np.concatenate([pts, anc.asset.mesh.vertices])) - c
    along = d @ u
    side = np.linalg.norm(d - along[:, None] * u, axis=1)
    return bool(np.any((along > 0) & (along <= reach) & (side <= radius)))
