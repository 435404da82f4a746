"""Goal relation ``tube_in_rack``: the test tube stands in one of the rack's holes."""

from __future__ import annotations

import numpy as np

from ...errors import AssetError
from ...geometry.se3 import make_T, rot_z
from ..asset import Asset
from ..relations import GoalRelation, register_relation

DROP_GAP = 5e-4  # [m] start the tube this far above the floor plate


def place_rack(anchor: Asset) -> np.ndarray:
    """``T_wa``: rack on the table at the origin, its row of holes along y (facing the +x camera)."""
    return np.eye(4)


def sample_tube_in_rack(target: Asset, anchor: Asset, T_wa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A tube standing upright in a random hole, its bottom just above the floor plate.

    Variation: the hole, the yaw about the tube axis, and a lateral offset within
    a quarter of the radial clearance.
    """
    ta, aa = target.annotations, anchor.annotations
    r_hole, r_tube = aa.scalars["hole_radius"], ta.scalars["radius"]
    clearance = r_hole - r_tube
    if clearance <= 0:
        raise AssetError(f"tube_in_rack: tube radius {r_tube:.4f} m does not fit hole radius {r_hole:.4f} m")
    if ta.scalars["length"] < aa.scalars["top_z"] + 0.01:
        raise AssetError("tube_in_rack: tube too short to stand out of the rack")
    n = int(aa.scalars["n_holes"])
    hole = aa.points[f"hole_{int(rng.integers(n))}"]
    ang = rng.uniform(0, 2 * np.pi)
    off = 0.25 * clearance * rng.uniform(0, 1) * np.array([np.cos(ang), np.sin(ang)])
    p_a = np.array([hole[0] + off[0], hole[1] + off[1], aa.scalars["floor_z"] + DROP_GAP])
    # Tube frame origin is its bottom point; the tube axis is along the hole axis.
    T_ao = make_T(rot_z(rng.uniform(0, 2 * np.pi)), p_a - ta.points["bottom"])
    return T_wa @ T_ao


TUBE_IN_RACK = register_relation(
    GoalRelation(
        name="tube_in_rack",
        target_kinds=("test_tube",),
        anchor_kinds=("tube_rack",),
        needs_wall=False,
        place_anchor=place_rack,
        sample_goal=sample_tube_in_rack,
    )
)
