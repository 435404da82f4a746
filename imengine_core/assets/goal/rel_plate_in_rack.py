"""Relation ``plate_in_rack``: the plate stands in a slot of a dish rack, its rim wedged between two rails.

The goal is an equilibrium found from the annotations: the plate stands upright
with its lowest rim point on the rack floor inside slot ``k``, tilted by a small
angle about the rail direction so that its underside leans on rail ``k + 1``
(the underside is the plate's convex side, where its collision hull is exact).
"""

from __future__ import annotations

import numpy as np
import trimesh

from ...errors import AssetError
from ...geometry.se3 import make_T, rot_z
from ..asset import Asset, Region
from ..relations import GoalRelation, register_relation

LEAN_DEG = (6.0, 16.0)  # range of lean angles tried [deg]
CONTACT_GAP = 3e-4  # clearance left at the leaning contact [m]
CLEARANCE = 1.5e-3  # minimum clearance to every other rail [m]


def rail_regions(anchor: Asset, k: int) -> list[Region]:
    A = anchor.annotations
    return [A.regions[n] for n in sorted(A.regions) if n.startswith(f"rail{k}_")]


def _axis_samples(reg: Region, n: int = 25) -> np.ndarray:
    t = np.linspace(-reg.half_extents[2], reg.half_extents[2], n)
    return reg.center + t[:, None] * reg.R[:, 2]


def _gap(hull: trimesh.Trimesh, T: np.ndarray, regions: list[Region]) -> float:
    """Smallest surface distance [m] between the posed hull and capsule regions (< 0: overlap)."""
    pts = np.concatenate([_axis_samples(r) for r in regions])
    local = (pts - T[:3, 3]) @ T[:3, :3]
    planes = np.einsum("fi,fi->f", hull.face_normals, hull.triangles[:, 0])
    plane_d = (local @ hull.face_normals.T - planes).max(axis=1)  # < 0 inside the hull
    # Exact distance outside: nearest point over all triangles (trimesh, pairwise).
    F, P = len(hull.faces), len(local)
    near = trimesh.triangles.closest_point(np.tile(hull.triangles, (P, 1, 1)), np.repeat(local, F, axis=0))
    d = np.linalg.norm(near - np.repeat(local, F, axis=0), axis=1).reshape(P, F).min(axis=1)
    signed = np.where(plane_d < 0, plane_d, d)
    return float(signed.min() - regions[0].radius)


def leaning_pose(target: Asset, anchor: Asset, k: int, theta: float, y: float, spin: float) -> np.ndarray | None:
    """Plate pose ``T_ao`` in slot ``k`` leaning by ``theta`` [rad] on rail ``k + 1``; None if it collides."""
    A = anchor.annotations
    hull = trimesh.Trimesh(np.concatenate([c.vertices for c in target.collision]), process=False).convex_hull
    floor = A.scalars["floor_z"]
    # Plate axis (object z) points back to -x tilted down; the underside faces rail k + 1 at +x.
    e_up = np.array([np.sin(theta), 0.0, np.cos(theta)])
    n_top = -np.array([np.cos(theta), 0.0, -np.sin(theta)])
    x_o = np.cross(np.cross(n_top, e_up), n_top)
    R0 = np.stack([x_o, np.cross(n_top, x_o), n_top], axis=1)
    c, s = np.cos(spin), np.sin(spin)
    R = R0 @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])  # the plate is round: spin about its axis
    V = hull.vertices @ R.T
    t = np.array([0.0, y, floor + 2e-4 - V[:, 2].min()])
    front = rail_regions(anchor, k + 1)
    x_lo, x_hi = A.points[f"rail{k}"][0], A.points[f"rail{k + 1}"][0]
    # Slide the plate toward +x from behind its slot until it first meets the front rail
    # (coarse steps), then bisect that step down to the contact.
    def gap_at(x: float) -> float:
        return _gap(hull, make_T(R, np.array([x, t[1], t[2]])), front)

    r = A.scalars["rail_radius"]
    i_low = int(np.argmin(V[:, 2]))
    lo = x_lo + r - V[i_low, 0]  # lowest rim point touching the back rail
    while gap_at(lo + 0.002) > CONTACT_GAP:
        lo += 0.002
        if lo + V[i_low, 0] > x_hi:
            return None
    hi = lo + 0.002
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap_at(mid) > CONTACT_GAP else (lo, mid)
    t[0] = lo
    T = make_T(R, t)
    low = V[i_low] + t
    if not (x_lo + r + CLEARANCE < low[0] < x_hi - r - CLEARANCE):
        return None
    others = [rail_regions(anchor, j) for j in range(int(A.scalars["n_rails"])) if j != k + 1]
    if any(_gap(hull, T, regs) < CLEARANCE for regs in others):
        return None
    return T


def place_dish_rack(anchor: Asset) -> np.ndarray:
    """The rack stands at the origin, its slot normal turned 60 deg from the camera axis."""
    return make_T(rot_z(np.pi / 3), np.zeros(3))


def sample_plate_goal(target: Asset, anchor: Asset, T_wa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """An upright plate in a random slot, leaning one way or the other by a random angle."""
    A = anchor.annotations
    n_slots = int(A.scalars["n_slots"])
    for _ in range(30):
        k = int(rng.integers(n_slots))
        theta = np.radians(rng.uniform(*LEAN_DEG))
        T_ao = leaning_pose(target, anchor, k, theta, rng.uniform(-0.004, 0.004), rng.uniform(-np.pi, np.pi))
        if T_ao is None:
            continue
        if rng.random() < 0.5:  # lean the other way: the rack is symmetric about the slot centre
            c = A.points[f"slot{k}_center"]
            flip = make_T(rot_z(np.pi), c) @ make_T(None, -c)
            T_ao = flip @ T_ao
        return T_wa @ T_ao
    raise AssetError(f"plate_in_rack: no slot of '{anchor.kind}' fits this plate")


PLATE_IN_RACK = register_relation(
    GoalRelation(
        name="plate_in_rack",
        target_kinds=("plate",),
        anchor_kinds=("dish_rack_1", "dish_rack_2"),
        needs_wall=False,
        place_anchor=place_dish_rack,
        sample_goal=sample_plate_goal,
    )
)
