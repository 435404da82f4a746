"""Wine racks (goal anchors of ``bottle_on_rack`` and ``bottle_in_cell``).

``wine_rack_1``: a stepped cradle rack. Each tier is a pair of round rails along
y between two wooden end boards; a bottle lies across the rails' groove with its
axis along y. Tier 0 is the lowest and frontmost (largest x); each further tier
is higher and further back, so a camera at +x sees every cradle.

``wine_rack_2``: a grid of square cells open along x (towards the camera); a
bottle lies on the floor of a cell with its axis along x.

Anchor frames: z up, the rack stands on z = 0, centred on the origin in x and y.
"""

from __future__ import annotations

import numpy as np
import trimesh
from pydantic import Field

from .. import primitives as P
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..registry import AssetParams, register

RAIL_SECTIONS = 32
WOOD = (0.55, 0.38, 0.22)


class WineRack1Params(AssetParams):
    """Stepped rail rack; lengths in [m], mass in [kg]."""

    n_tiers: int = Field(2, ge=1, le=3, description="number of cradles (tiers)")
    rail_radius: float = Field(0.006, ge=0.005, le=0.008, description="[m]")
    rail_gap: float = Field(0.048, ge=0.04, le=0.055, description="centre distance of a tier's two rails [m]")
    tier_rise: float = Field(0.10, ge=0.09, le=0.11, description="height step between tiers [m]")
    tier_step: float = Field(0.11, ge=0.10, le=0.12, description="depth step between tiers [m]")
    inner_width: float = Field(0.42, ge=0.40, le=0.45, description="clear span between the end boards [m]")
    board_thickness: float = Field(0.018, ge=0.015, le=0.02, description="[m]")
    base_height: float = Field(0.05, ge=0.04, le=0.06, description="height of the lowest rails [m]")
    mass: float = Field(2.0, ge=1.5, le=3.0, description="[kg]")


class WineRack2Params(AssetParams):
    """Cell (cubby) rack; lengths in [m], mass in [kg]."""

    n_cols: int = Field(3, ge=2, le=4, description="cells along y")
    n_rows: int = Field(2, ge=1, le=3, description="cells along z")
    cell_size: float = Field(0.10, ge=0.095, le=0.11, description="inner side of a square cell [m]")
    depth: float = Field(0.23, ge=0.20, le=0.26, description="cell depth along x [m]")
    board_thickness: float = Field(0.012, ge=0.01, le=0.015, description="[m]")
    mass: float = Field(4.0, ge=3.0, le=6.0, description="[kg]")


def _wood_visual(meshes: list[trimesh.Trimesh], seed: int) -> VisualPart:
    tex = P.noise_texture(WOOD, amplitude=0.18, seed=seed)
    return VisualPart(P.with_box_uv(P.concatenate(meshes), scale=5.0), rgba=(*WOOD, 1.0), texture=tex)


@register("wine_rack_1", WineRack1Params, role="goal_anchor")
def wine_rack_1(p: WineRack1Params) -> AssetDesign:
    """Stepped rack of rail pairs between two end boards."""
    n, g, t = p.n_tiers, p.rail_gap, p.board_thickness
    xs = ((n - 1) / 2 - np.arange(n)) * p.tier_step
    zs = p.base_height + np.arange(n) * p.tier_rise
    y_out = p.inner_width / 2 + t
    rails, boards = [], []
    for x, z in zip(xs, zs, strict=True):
        for dx in (-g / 2, g / 2):
            rails.append(P.cylinder_between([x + dx, -y_out, z], [x + dx, y_out, z], p.rail_radius,
                                             sections=RAIL_SECTIONS))
        h = z + 0.015
        for s in (-1.0, 1.0):
            boards.append(P.box((g + 0.04, t, h), center=(x, s * (p.inner_width / 2 + t / 2), h / 2)))
    visual = [_wood_visual(boards, seed=5), VisualPart(P.concatenate(rails), rgba=(0.72, 0.72, 0.74, 1.0))]
    ann = Annotations(
        points={f"cradle_{k}": np.array([x, 0.0, z]) for k, (x, z) in enumerate(zip(xs, zs, strict=True))},
        axes={"cradle_axis": np.array([0.0, 1.0, 0.0])},
        scalars={"n_cradles": float(n), "rail_radius": p.rail_radius, "rail_gap": g, "inner_width": p.inner_width},
    )
    return AssetDesign(visual=visual, collision=[CollisionPart(m, convex=True) for m in rails + boards],
                       mass=p.mass, annotations=ann)


@register("wine_rack_2", WineRack2Params, role="goal_anchor")
def wine_rack_2(p: WineRack2Params) -> AssetDesign:
    """Grid of square cells built from shelf and divider boards."""
    s, t, D = p.cell_size, p.board_thickness, p.depth
    W = p.n_cols * s + (p.n_cols + 1) * t
    H = p.n_rows * s + (p.n_rows + 1) * t
    shelves = [P.box((D, W, t), center=(0.0, 0.0, t / 2 + i * (s + t))) for i in range(p.n_rows + 1)]
    dividers = [P.box((D, t, H - 2 * t), center=(0.0, -W / 2 + t / 2 + j * (s + t), H / 2))
                for j in range(p.n_cols + 1)]
    points = {}
    for r in range(p.n_rows):
        for c in range(p.n_cols):
            points[f"cell_{r * p.n_cols + c}"] = np.array([0.0, -W / 2 + t + c * (s + t) + s / 2, t + r * (s + t)])
    ann = Annotations(
        points=points,
        axes={"cell_axis": np.array([1.0, 0.0, 0.0])},
        scalars={"n_cells": float(p.n_rows * p.n_cols), "cell_size": s, "front_x": D / 2, "back_x": -D / 2},
    )
    boards = shelves + dividers
    return AssetDesign(visual=[_wood_visual(boards, seed=8)], collision=[CollisionPart(m, convex=True) for m in boards],
                       mass=p.mass, annotations=ann)
