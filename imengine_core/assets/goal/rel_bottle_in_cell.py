"""Goal relation ``bottle_in_cell``: the wine bottle lies in a cell of a cubby rack, neck out."""

from __future__ import annotations

import numpy as np

from ...errors import AssetError
from ...geometry.se3 import make_T, transform_points
from ..asset import Asset
from ..relations import GoalRelation, register_relation
from .rel_bottle_on_rack import lying_rotation

DROP_GAP = 5e-4  # [m] start the bottle this far above the cell floor
BACK_GAP = 5e-3  # [m] minimum set-back of the base from the rack's back edge


def place_cell_rack(anchor: Asset) -> np.ndarray:
    """``T_wa``: rack on the table at the origin, cells open towards the +x camera."""
    return np.eye(4)


def sample_bottle_in_cell(target: Asset, anchor: Asset, T_wa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Bottle in a random cell, base towards the back, neck out of the front; facet down on the floor."""
    ta, aa = target.annotations, anchor.annotations
    R_b, s = ta.scalars["body_radius"], aa.scalars["cell_size"]
    depth = aa.scalars["front_x"] - aa.scalars["back_x"]
    if 2 * R_b > s - 0.006:
        raise AssetError(f"bottle_in_cell: bottle diameter {2 * R_b:.3f} m does not fit cell {s:.3f} m")
    com_x = float(ta.points["com"] @ ta.axes["bottle_axis"])
    if com_x > depth - BACK_GAP - 0.03:
        raise AssetError("bottle_in_cell: cell too shallow to hold the bottle's centre of mass")
    cell = aa.points[f"cell_{int(rng.integers(int(aa.scalars['n_cells'])))}"]
    axis_a = aa.axes["cell_axis"]
    turn = int(rng.integers(int(ta.scalars["sections"])))
    R_ao = T_wa[:3, :3].T @ lying_rotation(target, T_wa[:3, :3] @ axis_a, turn)
    side = np.cross([0.0, 0.0, 1.0], axis_a)
    base_a = cell.copy()
    base_a += (aa.scalars["back_x"] + BACK_GAP + rng.uniform(0.0, 0.01) - cell @ axis_a) * axis_a
    base_a += rng.uniform(-0.5, 0.5) * (s / 2 - R_b - 0.003) * side
    t = base_a - R_ao @ ta.points["base"]
    low = min(transform_points(make_T(R_ao, t), h.vertices)[:, 2].min() for h in target.collision)
    t[2] += cell[2] + DROP_GAP - low
    return T_wa @ make_T(R_ao, t)


BOTTLE_IN_CELL = register_relation(
    GoalRelation(
        name="bottle_in_cell",
        target_kinds=("wine_bottle",),
        anchor_kinds=("wine_rack_2",),
        needs_wall=False,
        place_anchor=place_cell_rack,
        sample_goal=sample_bottle_in_cell,
    )
)
