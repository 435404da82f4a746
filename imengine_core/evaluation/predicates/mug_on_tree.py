"""Predicate ``mug_on_tree``: the mug hangs by its handle loop on a branch, touching only the tree."""

from __future__ import annotations

import numpy as np

from ...assets.asset import Asset
from ...geometry.se3 import inv_T, transform_points
from ..relations import RelationResult, RelationState, register_predicate

MAX_AXIS_ANGLE_DEG = 60.0  # branch direction vs handle-loop axis


@register_predicate("mug_on_tree")
def mug_on_tree(target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    """A branch threads the handle opening and the mug hangs below it, touching nothing but the tree.

    In the anchor frame, for each branch segment the point where its axis meets the
    handle-loop plane must lie inside the handle opening (an ellipse of the
    annotated half width/height around ``handle_center``) and on the segment,
    the branch must cross the loop at less than ``MAX_AXIS_ANGLE_DEG``, and the
    centre of mass must be below the branch.
    """
    T_ao = inv_T(state.T_wa) @ state.T_wo
    M, A = target.annotations, anchor.annotations
    c = transform_points(T_ao, M.points["handle_center"][None])[0]
    com = transform_points(T_ao, M.points["com"][None])[0]
    y = T_ao[:3, :3] @ M.axes["handle_axis"]
    x = T_ao[:3, :3] @ np.array([1.0, 0.0, 0.0])  # opening's half-width direction
    z = np.cross(x, y)
    hw, hh = M.scalars["handle_opening_half_width"], M.scalars["handle_opening_half_height"]
    L = A.scalars["branch_length"]
    best = None
    for k in range(int(A.scalars["n_branches"])):
        root, d = A.points[f"branch{k}_root"], A.axes[f"branch{k}_dir"]
        cosang = abs(d @ y)
        if cosang < np.cos(np.radians(MAX_AXIS_ANGLE_DEG)):
            continue
        s = ((c - root) @ y) / (d @ y)  # branch parameter where it meets the loop plane
        p = root + s * d - c
        e = (p @ x / hw) ** 2 + (p @ z / hh) ** 2
        if 0.0 <= s <= L and e <= 1.0 and (best is None or e < best[1]):
            best = (k, e, s, com[2] < root[2] + s * d[2])
    if best is None:
        return RelationResult(False, "no branch passes through the handle loop")
    k, e, s, below = best
    details = {"branch": k, "opening_fraction": float(e), "along_branch": float(s)}
    if not below:
        return RelationResult(False, "mug's centre of mass is not below the branch", details)
    if "anchor" not in state.touching:
        return RelationResult(False, "mug does not touch the tree", details)
    extra = set(state.touching) - {"anchor"}
    if extra:
        return RelationResult(False, f"mug also touches {sorted(extra)}", details)
    return RelationResult(True, "hangs on a branch", details)
