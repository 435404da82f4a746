"""Predicate ``plate_in_rack``: the plate stands upright in a slot, its rim between two rails."""

from __future__ import annotations

import numpy as np

from ...assets.asset import Asset
from ...geometry.se3 import inv_T
from ..relations import RelationResult, RelationState, register_predicate

MAX_TILT_DEG = 30.0  # plate axis vs the slot normal
FLOOR_TOL = 0.01  # lowest rim point above the rack floor [m]


@register_predicate("plate_in_rack")
def plate_in_rack(target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    """Upright plate whose lowest rim point rests on the rack floor between rails ``k`` and ``k + 1``.

    In the anchor frame: the plate axis is within ``MAX_TILT_DEG`` of the slot
    normal, the lowest rim point is within ``FLOOR_TOL`` of the floor, lies
    strictly between two consecutive rails and inside their span along y, and the
    plate touches the rack but not the table.
    """
    T_ao = inv_T(state.T_wa) @ state.T_wo
    P, A = target.annotations, anchor.annotations
    n = T_ao[:3, :3] @ P.axes["normal"]
    slot_n = A.axes["slot_normal"]
    tilt = float(np.degrees(np.arccos(np.clip(abs(n @ slot_n), 0, 1))))
    c = T_ao[:3, :3] @ P.points["center"] + T_ao[:3, 3]
    down = np.array([0.0, 0.0, -1.0])
    down_in_plane = down - (down @ n) * n
    if np.linalg.norm(down_in_plane) < 1e-6:
        return RelationResult(False, "plate lies flat", {"tilt_deg": tilt})
    low = c + P.scalars["rim_radius"] * down_in_plane / np.linalg.norm(down_in_plane)
    details = {"tilt_deg": tilt, "rim_bottom": low.tolist()}
    if tilt > MAX_TILT_DEG:
        return RelationResult(False, f"plate is not upright in the slot direction ({tilt:.0f} deg)", details)
    if abs(low[2] - A.scalars["floor_z"]) > FLOOR_TOL:
        return RelationResult(False, "rim does not rest on the rack floor", details)
    if abs(low[1]) > A.scalars["rail_half_span"]:
        return RelationResult(False, "rim is outside the rails' span", details)
    r = A.scalars["rail_radius"]
    xs = [A.points[f"rail{k}"][0] for k in range(int(A.scalars["n_rails"]))]
    slot = next((k for k in range(len(xs) - 1) if xs[k] + r < low[0] < xs[k + 1] - r), None)
    if slot is None:
        return RelationResult(False, "rim is not between two rails", details)
    details["slot"] = slot
    if "anchor" not in state.touching:
        return RelationResult(False, "plate does not touch the rack", details)
    if "table" in state.touching:
        return RelationResult(False, "plate touches the table", details)
    return RelationResult(True, f"wedged in slot {slot}", details)
