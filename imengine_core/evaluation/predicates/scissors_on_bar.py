"""Predicate ``scissors_on_bar``: the bar passes through a finger loop and carries the scissors."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...assets.asset import Asset
from ...geometry.se3 import inv_T, transform_points
from ..relations import RelationResult, RelationState, register_predicate

MAX_BAR_LOOP_ANGLE_DEG = 45.0  # bar direction vs loop normal


@register_predicate("scissors_on_bar")
def scissors_on_bar(target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    """True when the bar axis crosses a loop's plane inside its hole, the loop hangs below the bar
    axis, and the scissors touch the holder but not the table."""
    ta, aa = target.annotations, anchor.annotations
    T_oa = inv_T(state.T_wo) @ state.T_wa
    p0 = transform_points(T_oa, aa.points["bar_start"])
    p1 = transform_points(T_oa, aa.points["bar_end"])
    d = p1 - p0
    n = ta.axes["loop_normal"]
    cosang = abs(d @ n) / np.linalg.norm(d)
    details: dict[str, Any] = {"bar_loop_angle_deg": float(np.degrees(np.arccos(np.clip(cosang, 0, 1)))),
                               "touching": sorted(state.touching)}
    if details["bar_loop_angle_deg"] > MAX_BAR_LOOP_ANGLE_DEG:
        return RelationResult(False, f"bar runs {details['bar_loop_angle_deg']:.0f} deg off the loop normal", details)
    r_in = ta.scalars["loop_inner_radius"]
    z_w = inv_T(state.T_wo)[:3, :3] @ np.array([0.0, 0.0, 1.0])  # world up in the object frame
    hung = None
    for name in ("a", "b"):
        c = ta.points[f"loop_{name}_center"]
        t = ((c - p0) @ n) / (d @ n)
        q = p0 + t * d
        off = float(np.linalg.norm((q - c) - ((q - c) @ n) * n))
        details[f"loop_{name}_offset"] = off
        if -0.05 <= t <= 1.05 and off < r_in:
            hung = name
            details["loop_below_bar"] = float((q - c) @ z_w)
            break
    if hung is None:
        return RelationResult(False, "the bar passes through neither finger loop", details)
    if details["loop_below_bar"] <= 0:
        return RelationResult(False, "the loop centre is above the bar: not hanging", details)
    if "anchor" not in state.touching:
        return RelationResult(False, "scissors do not touch the holder", details)
    if "table" in state.touching:
        return RelationResult(False, "scissors rest on the table", details)
    return RelationResult(True, f"hanging by loop {hung}", details)
