"""Test-tube rack (goal anchor of ``tube_in_rack``).

Anchor frame: z up, the bottom plate lies on z = 0, the holes are in one row
along y (so a camera at +x sees the whole row), centred on the origin. A tube
dropped into a hole stands on the bottom plate and is kept upright by the
rim of its hole in the top plate.
"""

from __future__ import annotations

import numpy as np
import trimesh
from pydantic import Field

from ...errors import AssetError
from .. import primitives as P
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..registry import AssetParams, register

HOLE_SECTORS = 16  # convex pieces around each hole in the collision model


class TubeRackParams(AssetParams):
    """Rack with a perforated top plate; lengths in [m], mass in [kg]."""

    n_holes: int = Field(5, ge=3, le=6, description="holes in the row")
    hole_radius: float = Field(0.0098, ge=0.0095, le=0.0102, description="hole radius [m]")
    pitch: float = Field(0.026, ge=0.024, le=0.03, description="hole spacing along y [m]")
    depth: float = Field(0.05, ge=0.04, le=0.06, description="plate size along x [m]")
    top_height: float = Field(0.08, ge=0.075, le=0.09, description="height of the top plate's upper face [m]")
    plate_thickness: float = Field(0.005, ge=0.004, le=0.006, description="top and bottom plate thickness [m]")
    side_thickness: float = Field(0.008, ge=0.006, le=0.01, description="end panel thickness [m]")
    mass: float = Field(0.15, ge=0.08, le=0.3, description="[kg]")


def _ray_to_rect(a: float, hx: float, hy: float) -> np.ndarray:
    """Point where the ray from the origin at angle ``a`` leaves the rectangle ``|x|<=hx, |y|<=hy``."""
    d = np.array([np.cos(a), np.sin(a)])
    with np.errstate(divide="ignore"):
        t = min(hx / abs(d[0]) if abs(d[0]) > 1e-12 else np.inf, hy / abs(d[1]) if abs(d[1]) > 1e-12 else np.inf)
    return t * d


def holed_cell_pieces(
    center_xy: np.ndarray, hx: float, hy: float, r: float, z0: float, z1: float, sectors: int = HOLE_SECTORS
) -> list[trimesh.Trimesh]:
    """Convex pieces of a rectangular plate cell ``(2hx, 2hy)`` with a round hole of radius ``r``.

    Each sector between two hole angles is the hull of its two hole-edge points,
    the cell boundary points on the same rays and the cell corners inside the
    sector, extruded from ``z0`` to ``z1``: together they cover the cell minus
    an inscribed ``sectors``-gon of the hole.
    """
    if r >= min(hx, hy):
        raise AssetError("tube_rack: hole does not fit in its cell (raise pitch or depth)")
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    corner_ang = np.arctan2(corners[:, 1], corners[:, 0]) % (2 * np.pi)
    out = []
    for k in range(sectors):
        a0, a1 = 2 * np.pi * k / sectors, 2 * np.pi * (k + 1) / sectors
        pts = [r * np.array([np.cos(a0), np.sin(a0)]), r * np.array([np.cos(a1), np.sin(a1)]),
               _ray_to_rect(a0, hx, hy), _ray_to_rect(a1, hx, hy)]
        pts += [c for c, ca in zip(corners, corner_ang, strict=True) if a0 < ca < a1]
        xy = np.asarray(pts) + center_xy
        v = np.vstack([np.c_[xy, np.full(len(xy), z0)], np.c_[xy, np.full(len(xy), z1)]])
        out.append(trimesh.convex.convex_hull(v))
    return out


@register("tube_rack", TubeRackParams, role="goal_anchor")
def tube_rack(p: TubeRackParams) -> AssetDesign:
    """Two-plate test-tube rack: perforated top plate, bottom plate, two end panels."""
    n, t, ts = p.n_holes, p.plate_thickness, p.side_thickness
    inner_w = n * p.pitch
    W = inner_w + 2 * ts
    hole_y = (np.arange(n) - (n - 1) / 2) * p.pitch
    z_top0, z_top1 = p.top_height - t, p.top_height

    bottom = P.box((p.depth, W, t), center=(0.0, 0.0, t / 2))
    side_h = p.top_height - t
    sides = [P.box((p.depth, ts, side_h), center=(0.0, s * (W - ts) / 2, t + side_h / 2)) for s in (-1, 1)]
    plate_pieces = []
    for y in hole_y:
        plate_pieces += holed_cell_pieces(np.array([0.0, y]), p.depth / 2, p.pitch / 2, p.hole_radius, z_top0, z_top1)

    top_solid = P.box((p.depth, inner_w, t), center=(0.0, 0.0, p.top_height - t / 2))
    holes = [P.cylinder(p.hole_radius, 3 * t, center=(0.0, y, p.top_height - t / 2), sections=48) for y in hole_y]
    top_vis = P.difference(top_solid, holes)
    plastic = P.noise_texture((0.15, 0.45, 0.75), amplitude=0.12, seed=3)
    visual = [
        VisualPart(P.with_box_uv(top_vis, scale=8.0), rgba=(0.15, 0.45, 0.75, 1.0), texture=plastic),
        VisualPart(P.with_box_uv(P.concatenate([bottom, *sides]), scale=8.0),
                   rgba=(0.15, 0.45, 0.75, 1.0), texture=plastic),
    ]
    # The inscribed polygon of a hole is what a tube meets: its apothem is the usable radius.
    r_eff = p.hole_radius * np.cos(np.pi / HOLE_SECTORS)
    ann = Annotations(
        points={f"hole_{i}": np.array([0.0, y, p.top_height]) for i, y in enumerate(hole_y)},
        axes={"hole_axis": np.array([0.0, 0.0, 1.0]), "row_axis": np.array([0.0, 1.0, 0.0])},
        scalars={"n_holes": float(n), "hole_radius": float(r_eff), "top_z": p.top_height,
                 "top_bottom_z": z_top0, "floor_z": t},
    )
    collision = [CollisionPart(m, convex=True) for m in [bottom, *sides, *plate_pieces]]
    return AssetDesign(visual=visual, collision=collision, mass=p.mass, annotations=ann)
