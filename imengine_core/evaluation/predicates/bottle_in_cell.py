"""Predicate ``bottle_in_cell``: the bottle lies on the floor of one of the rack's cells."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...assets.asset import Asset
from ...geometry.se3 import inv_T, transform_points
from ..relations import RelationResult, RelationState, register_predicate

MAX_AXIS_ANGLE_DEG = 15.0  # bottle axis vs cell axis (either way round)
FLOOR_TOL = 5e-3  # [m] body axis height above the floor vs the body radius


@register_predicate("bottle_in_cell")
def bottle_in_cell(target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    """Bottle axis along the cell axis, body centre inside a cell and lying on its floor."""
    ta, aa = target.annotations, anchor.annotations
    T_ao = inv_T(state.T_wa) @ state.T_wo
    axis = T_ao[:3, :3] @ ta.axes["bottle_axis"]
    c_ax = aa.axes["cell_axis"]
    ang = float(np.degrees(np.arccos(np.clip(abs(axis @ c_ax), 0.0, 1.0))))
    p = transform_points(T_ao, ta.points["body_center"])
    s = aa.scalars["cell_size"]
    cells = np.array([aa.points[f"cell_{i}"] for i in range(int(aa.scalars["n_cells"]))])
    side = np.cross([0.0, 0.0, 1.0], c_ax)
    lateral = (p - cells) @ side
    height = p[2] - cells[:, 2]
    inside = (np.abs(lateral) < s / 2) & (height > 0) & (height < s)
    along = float(p @ c_ax)
    details: dict[str, Any] = {"axis_angle_deg": ang, "touching": sorted(state.touching), "along": along}
    if ang > MAX_AXIS_ANGLE_DEG:
        return RelationResult(False, f"bottle axis {ang:.0f} deg off the cell axis", details)
    if not inside.any() or not (aa.scalars["back_x"] < along < aa.scalars["front_x"]):
        return RelationResult(False, "bottle body centre is in no cell", details)
    k = int(np.flatnonzero(inside)[0])
    details.update(cell=k, lift=float(height[k] - ta.scalars["body_apothem"]))
    if abs(details["lift"]) > FLOOR_TOL:
        return RelationResult(False, f"bottle body {details['lift'] * 1000:.0f} mm off the cell floor", details)
    if "anchor" not in state.touching:
        return RelationResult(False, "bottle does not touch the rack", details)
    if "table" in state.touching:
        return RelationResult(False, "bottle touches the table", details)
    return RelationResult(True, f"bottle in cell {k}", details)
