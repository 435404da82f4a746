"""Goal relation ``bottle_on_rack``: the wine bottle lies across the two rails of a cradle."""

from __future__ import annotations

import numpy as np

from ...errors import AssetError
from ...geometry.se3 import make_T, rot_axis_angle, rot_z
from ..asset import Asset
from ..relations import GoalRelation, register_relation

DROP_GAP = 5e-4  # [m] start the bottle this far above its resting contact


def place_rack(anchor: Asset) -> np.ndarray:
    """``T_wa``: rack on the table at the origin, its cradles stepping back from the +x camera."""
    return np.eye(4)


def lying_rotation(bottle: Asset, direction_w: np.ndarray, roll_steps: int = 0) -> np.ndarray:
    """``R_wo`` of the bottle lying on a body facet with its axis along horizontal ``direction_w``.

    Starts from the bottle's rest rotation (a facet of the body polygon down) and
    turns it about world z; ``roll_steps`` turns it first about its own axis by
    multiples of the facet angle, which keeps a facet down.
    """
    R_rest = bottle.rest_rotation
    a = R_rest @ bottle.annotations.axes["bottle_axis"]
    d = np.asarray(direction_w, float)
    yaw = np.arctan2(d[1], d[0]) - np.arctan2(a[1], a[0])
    n = int(bottle.annotations.scalars["sections"])
    roll = rot_axis_angle(bottle.annotations.axes["bottle_axis"], 2 * np.pi * roll_steps / n)
    return rot_z(yaw) @ R_rest @ roll


def sample_bottle_on_rack(target: Asset, anchor: Asset, T_wa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Bottle on a random cradle, neck to either side, shifted a little along the rails."""
    ta, aa = target.annotations, anchor.annotations
    R_b, r_r, g = ta.scalars["body_radius"], aa.scalars["rail_radius"], aa.scalars["rail_gap"]
    L, W = ta.scalars["length"], aa.scalars["inner_width"]
    if R_b + r_r <= g / 2 + 5e-3:
        raise AssetError("bottle_on_rack: the bottle would fall between the rails (rail_gap too wide)")
    if L > W - 0.01:
        raise AssetError(f"bottle_on_rack: bottle length {L:.3f} m does not fit the rack span {W:.3f} m")
    k = int(rng.integers(int(aa.scalars["n_cradles"])))
    sign = float(rng.choice([-1.0, 1.0]))
    axis_a = aa.axes["cradle_axis"]
    R_ao = lying_rotation(target, sign * (T_wa[:3, :3] @ axis_a), int(rng.integers(int(ta.scalars["sections"]))))
    R_ao = T_wa[:3, :3].T @ R_ao
    h = np.sqrt((R_b + r_r) ** 2 - (g / 2) ** 2) + DROP_GAP
    y_off = rng.uniform(-0.5, 0.5) * (W - L) / 2
    mid_a = aa.points[f"cradle_{k}"] + h * np.array([0.0, 0.0, 1.0]) + y_off * axis_a
    # The bottle's length midpoint lies on its axis.
    t = mid_a - R_ao @ (0.5 * L * ta.axes["bottle_axis"])
    return T_wa @ make_T(R_ao, t)


BOTTLE_ON_RACK = register_relation(
    GoalRelation(
        name="bottle_on_rack",
        target_kinds=("wine_bottle",),
        anchor_kinds=("wine_rack_1",),
        needs_wall=False,
        place_anchor=place_rack,
        sample_goal=sample_bottle_on_rack,
    )
)
