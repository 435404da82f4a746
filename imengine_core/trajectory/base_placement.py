"""Where the robot's base stands: candidate base poses on the table top, facing what the arm must reach.

For the xArm7 with its gripper: beside the scene (``default_base_pose``, ``candidate_base_poses``)
or around the TCP poses of a grasp (``grasp_base_poses``); for the arm with the ShadowHand:
behind the forearm at the pre-grasp (``candidate_bases``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..geometry.se3 import inv_T, make_T, rot_z, transform_points
from ..sim.scene import SceneLayout, SceneObject, Table
from .arm_hand_settings import ArmHandSettings

if TYPE_CHECKING:
    from .arm_hand_plan import HandGrasp

# Height of joint 2 (the shoulder) above the base [m] and the distance from the shoulder to the
# flange that the fallback xArm7 reaches comfortably (its published reach is 700 mm) [m].
SHOULDER_Z = 0.267
COMFORT_REACH = 0.6
TCP_OFFSET = 0.172  # TCP past the flange along the approach axis [m]

_DEFAULT_SETTINGS = ArmHandSettings()  # frozen: one instance serves every call


def default_base_pose(layout: SceneLayout, offset: float = 0.4) -> np.ndarray:
    """Robot base beside the scene at +y, facing -y (the camera at +x sees it side-on).

    The base stands ``offset`` [m] past the largest +y extent of the objects, at the
    mean x of the objects, on the table top.
    """
    ys, xs = [], []
    for o in layout.objects:
        ys.append(_bounds_corners(o)[:, 1].max())
        xs.append(o.T_wo[0, 3])
    return make_T(rot_z(-np.pi / 2), [float(np.mean(xs)), max(ys) + offset, 0.0])


def candidate_base_poses(layout: SceneLayout, offsets: tuple = (0.4, 0.25), shifts: tuple = (0.0, 0.15, -0.15),
                         sides: tuple = (1, -1), reach: np.ndarray | None = None) -> list[np.ndarray]:
    """Robot base placements to try, the default (``default_base_pose``) first, then alternating sides.

    With ``reach`` (``(2, 3)`` world points, e.g. the grasp at the start and the goal), bases
    beside their midpoint facing it come right after the default (``_midpoint_bases``).

    On each side (``+1``: +y facing -y, ``-1``: -y facing +y), ``offsets`` [m] past the
    objects' extent on that side and ``shifts`` [m] along x from their mean x.
    """
    ys_lo, ys_hi, xs = [], [], []
    for o in layout.objects:
        c = _bounds_corners(o)
        ys_lo.append(c[:, 1].min())
        ys_hi.append(c[:, 1].max())
        xs.append(o.T_wo[0, 3])
    x0 = float(np.mean(xs))
    out = []
    for off in offsets:
        for dx in shifts:
            for side in sides:
                y = max(ys_hi) + off if side > 0 else min(ys_lo) - off
                out.append(make_T(rot_z(-side * np.pi / 2), [x0 + dx, y, 0.0]))
    if reach is not None:
        out[1:1] = _midpoint_bases(layout, reach)
    return out


def _midpoint_bases(layout: SceneLayout, reach: np.ndarray, distance: float = 0.35,
                    keep_out: float = 0.12) -> list[np.ndarray]:
    """Bases ``distance`` [m] to either side of the midpoint of two points to reach, facing it,
    left out where they would stand within ``keep_out`` [m] of an object's footprint."""
    a, b = np.asarray(reach, float)[:2, :2]
    mid, u = (a + b) / 2, b - a
    n = np.array([-u[1], u[0]]) / max(np.linalg.norm(u), 1e-9)
    boxes = _footprints(layout, keep_out)
    out = []
    for side in (1, -1):
        p = mid + side * distance * n
        if not _inside(p, boxes):
            out.append(_facing(p, mid))
    return out


def grasp_base_poses(layout: SceneLayout, T_wg: np.ndarray, n: int = 3, radii: tuple = (0.3, 0.4, 0.5, 0.6),
                     n_bearings: int = 24, keep_out: float = 0.12) -> list[np.ndarray]:
    """Base placements for a grasp, best first, from the TCP poses it must reach.

    Candidates stand on circles around the midpoint of the flange points (TCP backed
    off along the approach axis), facing it. A candidate is kept when every flange
    point is within ``COMFORT_REACH`` of its shoulder, it is ``keep_out`` [m] clear of
    every object's footprint and in front of the wall; candidates are ranked by the
    farthest flange distance plus a penalty where the gripper approaches towards the
    base (the arm would have to reach around its own wrist).

    Args:
        layout: the scene.
        T_wg: ``(P, 4, 4)`` TCP poses to reach (the grasp at the start, the goal).
        n: how many to return.
        radii: circle radii [m].
        n_bearings: candidates per circle.
        keep_out: clearance from object footprints [m].
    """
    T_wg = np.asarray(T_wg, float)
    flange = T_wg[:, :3, 3] - TCP_OFFSET * T_wg[:, :3, 2]
    approach = T_wg[:, :2, 2]
    mid = flange[:, :2].mean(axis=0)
    boxes = _footprints(layout, keep_out)
    wall_x = layout.wall.x + keep_out if layout.wall is not None else -np.inf
    scored = []
    for r in radii:
        for th in np.linspace(0, 2 * np.pi, n_bearings, endpoint=False):
            p = mid + r * np.array([np.cos(th), np.sin(th)])
            if p[0] < wall_x or _inside(p, boxes):
                continue
            shoulder = np.array([p[0], p[1], SHOULDER_Z])
            dist = np.linalg.norm(flange - shoulder, axis=1)
            if dist.max() > COMFORT_REACH:
                continue
            u = flange[:, :2] - p
            u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
            towards = np.maximum(0.0, -np.einsum("ij,ij->i", approach, u))
            scored.append((dist.max() + 0.3 * towards.sum(), p))
    scored.sort(key=lambda x: x[0])
    return [_facing(p, mid) for _, p in scored[:n]]


def candidate_bases(grasp: HandGrasp, T_flange_r: np.ndarray, table: Table | None = None,
                    settings: ArmHandSettings = _DEFAULT_SETTINGS, keep_out: np.ndarray | None = None,
                    keep_out_radius: float = 0.15, reach_out: float = 0.3) -> list[np.ndarray]:
    """Arm base poses behind the ShadowHand's flange at the pre-grasp, facing it, on the table.

    The base stands ``base_distances`` [m] from the flange's horizontal position, along the
    horizontal part of the forearm's direction pointing away from the fingers (the palm
    normal's back-off direction when the forearm is near vertical), turned by
    ``base_yaws_deg`` about the flange; bases more than ``reach_out`` [m] past the table's edge
    (a base beyond the edge stands on a pedestal at table height) or within ``keep_out_radius``
    [m] of ``keep_out`` (the object's position) are left out.
    """
    table = Table() if table is None else table
    T_wf = grasp.T_wr @ inv_T(T_flange_r)
    p = T_wf[:2, 3]
    back = -grasp.T_wr[:2, 2]  # fingers -> forearm, horizontal part
    if np.linalg.norm(back) < 0.3:
        back = grasp.T_wr[:2, 1]  # palm normal's back-off
    back = back / max(np.linalg.norm(back), 1e-9)
    out = []
    for d in settings.base_distances:
        for yaw in settings.base_yaws_deg:
            c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
            u = np.array([c * back[0] - s * back[1], s * back[0] + c * back[1]])
            b = p + d * u
            if abs(b[0] - table.x) > table.size_x / 2 + reach_out or abs(b[1] - table.y) > table.size_y / 2 + reach_out:
                continue
            if keep_out is not None and np.linalg.norm(b - np.asarray(keep_out)[:2]) < keep_out_radius:
                continue
            out.append(_facing(b, p))
    return out


def _bounds_corners(o: SceneObject) -> np.ndarray:
    """``(2, 3)`` the min and max corners of the object's bounding box, turned and moved with it."""
    return (o.T_wo[:3, :3] @ o.asset.bounds.T).T + o.T_wo[:3, 3]


def _footprints(layout: SceneLayout, keep_out: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each object's horizontal bounding box ``(lo, hi)`` of its mesh in the world, grown by ``keep_out`` [m]."""
    boxes = []
    for o in layout.objects:
        c = transform_points(o.T_wo, o.asset.mesh.vertices)[:, :2]
        boxes.append((c.min(axis=0) - keep_out, c.max(axis=0) + keep_out))
    return boxes


def _inside(p: np.ndarray, boxes: list[tuple[np.ndarray, np.ndarray]]) -> bool:
    return any(np.all(p > lo) and np.all(p < hi) for lo, hi in boxes)


def _facing(p: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Base pose at the horizontal position ``p`` on the table top, its x axis towards ``target``."""
    yaw = np.arctan2(*(target - p)[::-1])
    return make_T(rot_z(yaw), [p[0], p[1], 0.0])
