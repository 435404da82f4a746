"""Predicate ``bottle_on_rack``: the bottle lies across the rails of one of the rack's cradles."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...assets.asset import Asset
from ...geometry.se3 import inv_T, transform_points
from ..relations import RelationResult, RelationState, register_predicate

MAX_AXIS_ANGLE_DEG = 10.0  # bottle axis vs cradle axis
SEAT_TOL = 8e-3  # [m] body axis vs its seat in the groove, across the cradle


@register_predicate("bottle_on_rack")
def bottle_on_rack(target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    """Bottle axis along the cradle axis, body seated in a cradle's groove, carried by the rack only."""
    ta, aa = target.annotations, anchor.annotations
    T_ao = inv_T(state.T_wa) @ state.T_wo
    axis = T_ao[:3, :3] @ ta.axes["bottle_axis"]
    c_ax = aa.axes["cradle_axis"]
    ang = float(np.degrees(np.arccos(np.clip(abs(axis @ c_ax), 0.0, 1.0))))
    p = transform_points(T_ao, ta.points["body_center"])
    R_b, r_r, g = ta.scalars["body_radius"], aa.scalars["rail_radius"], aa.scalars["rail_gap"]
    h = np.sqrt(max((R_b + r_r) ** 2 - (g / 2) ** 2, 0.0))
    seats = np.array([aa.points[f"cradle_{k}"] + [0.0, 0.0, h] for k in range(int(aa.scalars["n_cradles"]))])
    v = p - seats
    v -= np.outer(v @ c_ax, c_ax)
    d = np.linalg.norm(v, axis=1)
    k = int(np.argmin(d))
    details: dict[str, Any] = {"axis_angle_deg": ang, "cradle": k, "seat_offset": float(d[k]),
                               "along": float(p @ c_ax), "touching": sorted(state.touching)}
    if ang > MAX_AXIS_ANGLE_DEG:
        return RelationResult(False, f"bottle axis {ang:.0f} deg off the cradle axis", details)
    if d[k] > SEAT_TOL:
        return RelationResult(False, f"bottle body {d[k] * 1000:.0f} mm from the nearest cradle seat", details)
    if abs(details["along"]) > aa.scalars["inner_width"] / 2:
        return RelationResult(False, "bottle body is outside the rack span", details)
    if "anchor" not in state.touching:
        return RelationResult(False, "bottle does not touch the rack", details)
    if "table" in state.touching:
        return RelationResult(False, "bottle touches the table", details)
    return RelationResult(True, f"bottle on cradle {k}", details)
