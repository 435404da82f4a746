"""Predicate ``tube_in_rack``: the tube stands upright in a hole, resting in the rack."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...assets.asset import Asset
from ...geometry.se3 import inv_T, transform_points
from ..relations import RelationResult, RelationState, register_predicate

MAX_TILT_DEG = 8.0  # a tube leaning on the rim of its hole tilts by clearance / height (~2 deg)
AXIS_TOL = 1.5e-3  # [m] slack on "the axis passes through the hole"
FLOOR_TOL = 3e-3  # [m] how far above the floor plate the bottom may be


@register_predicate("tube_in_rack")
def tube_in_rack(target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    """Tube axis within ``MAX_TILT_DEG`` of the hole axis, through a hole, bottom on the floor plate."""
    ta, aa = target.annotations, anchor.annotations
    T_ao = inv_T(state.T_wa) @ state.T_wo
    axis = T_ao[:3, :3] @ ta.axes["tube_axis"]
    tilt = float(np.degrees(np.arccos(np.clip(axis @ aa.axes["hole_axis"], -1.0, 1.0))))
    bottom = transform_points(T_ao, ta.points["bottom"])
    top_z = aa.scalars["top_z"]
    # Where the tube axis crosses the top plate.
    s = (top_z - bottom[2]) / axis[2] if abs(axis[2]) > 1e-6 else np.inf
    cross = bottom + s * axis if np.isfinite(s) else np.full(3, np.inf)
    holes = np.array([aa.points[f"hole_{i}"] for i in range(int(aa.scalars["n_holes"]))])
    d = np.linalg.norm(holes[:, :2] - cross[:2], axis=1)
    k = int(np.argmin(d))
    details: dict[str, Any] = {"tilt_deg": tilt, "hole": k, "axis_offset": float(d[k]),
                               "bottom_height": float(bottom[2] - aa.scalars["floor_z"]),
                               "touching": sorted(state.touching)}
    if tilt > MAX_TILT_DEG:
        return RelationResult(False, f"tube tilted {tilt:.1f} deg from the hole axis", details)
    if d[k] > aa.scalars["hole_radius"] - ta.scalars["radius"] + AXIS_TOL:
        return RelationResult(False, f"tube axis {d[k] * 1000:.1f} mm from the nearest hole centre", details)
    if not (-FLOOR_TOL <= details["bottom_height"] <= FLOOR_TOL):
        return RelationResult(False, f"tube bottom {details['bottom_height'] * 1000:.1f} mm from the floor plate",
                              details)
    if "anchor" not in state.touching:
        return RelationResult(False, "tube does not touch the rack", details)
    return RelationResult(True, f"tube in hole {k}", details)
