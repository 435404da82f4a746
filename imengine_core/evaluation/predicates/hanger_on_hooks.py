"""Predicate ``hanger_on_hooks``: the hanger's hook is over a hook arm and the hanger hangs from it."""

from __future__ import annotations

import numpy as np

from ...assets.asset import Asset
from ...geometry.se3 import inv_T, transform_points
from ..relations import RelationResult, RelationState, register_predicate

MAX_AXIS_ANGLE_DEG = 45.0  # hook-bend axis vs arm axis


@register_predicate("hanger_on_hooks")
def hanger_on_hooks(target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    """A hook arm threads the hanger's bend, with the bend's centre above the arm and the hanger below.

    In the anchor frame, for some arm: the bend axis is within ``MAX_AXIS_ANGLE_DEG``
    of the arm, the bend centre projects onto the arm (between plate and tip), lies
    within the bend radius of the arm's axis and below it (the arm
    sits in the top of the bend), the centre of mass is
    below the arm, and the hanger touches the hooks but not the table.
    """
    T_ao = inv_T(state.T_wa) @ state.T_wo
    H, A = target.annotations, anchor.annotations
    c = transform_points(T_ao, H.points["hook_center"][None])[0]
    com = transform_points(T_ao, H.points["com"][None])[0]
    y = T_ao[:3, :3] @ H.axes["hook_axis"]
    ax = A.axes["arm_axis"]
    if abs(y @ ax) < np.cos(np.radians(MAX_AXIS_ANGLE_DEG)):
        return RelationResult(False, "hook bend is not across the arms")
    rho = H.scalars["hook_radius"]
    for k in range(int(A.scalars["n_hooks"])):
        root, end = A.points[f"hook{k}_root"], A.points[f"hook{k}_end"]
        s = (c - root) @ ax
        off = c - (root + s * ax)
        if 0.0 <= s <= np.linalg.norm(end - root) and np.linalg.norm(off) < rho and off[2] < 0:
            details = {"hook": k, "along_arm": float(s), "bend_offset": float(np.linalg.norm(off))}
            if com[2] >= root[2]:
                return RelationResult(False, "hanger is not below the hook", details)
            if "anchor" not in state.touching:
                return RelationResult(False, "hanger does not touch the hooks", details)
            if "table" in state.touching:
                return RelationResult(False, "hanger touches the table", details)
            return RelationResult(True, f"hangs on hook {k}", details)
    return RelationResult(False, "no hook arm passes through the hanger's hook")
