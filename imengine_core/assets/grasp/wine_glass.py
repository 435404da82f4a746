"""Wine glass: a foot (base disc), a stem and a hollow bowl.

Object frame: z up along the glass axis, origin at the centre of the foot's
underside (lowest point at z = 0); the glass stands upright
(``rest_rotation = I``). Visual parts, in order (``PARTS``): base, stem, bowl.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..asset import Annotations, AssetDesign, CollisionPart, Region, VisualPart
from ..mesh_asset import surface_region
from ..primitives import cylinder, revolve
from ..registry import AssetParams, register

PARTS = ("base", "stem", "bowl")
REGION_PAD = 0.002  # [m]
GLASS_DENSITY = 2500.0  # [kg/m^3] soda-lime glass
# CoACD gets a coarser, thicker-walled bowl: the outer surface is the same, and
# a 3 mm wall at 20 sections decomposes in about a second.
COLLISION_WALL = 0.003  # [m]
COLLISION_SECTIONS = 20

_TINTS = ((0.86, 0.90, 0.93), (0.90, 0.88, 0.80), (0.80, 0.86, 0.82), (0.92, 0.86, 0.90))


class WineGlassParams(AssetParams):
    """Glass dimensions [m] and opacity (alpha of the rendered glass)."""

    base_radius: float = Field(0.035, ge=0.030, le=0.040)
    base_thickness: float = Field(0.004, ge=0.003, le=0.005)
    stem_radius: float = Field(0.0042, ge=0.0035, le=0.005)
    stem_length: float = Field(0.075, ge=0.06, le=0.10)
    bowl_radius: float = Field(0.042, ge=0.035, le=0.048)  # widest outer radius
    bowl_height: float = Field(0.09, ge=0.07, le=0.105)
    widest_at: float = Field(0.42, ge=0.32, le=0.52)  # fraction of the bowl height
    mouth_ratio: float = Field(0.82, ge=0.70, le=0.95)  # mouth radius / widest radius
    wall: float = Field(0.0014, ge=0.0010, le=0.0018)
    opacity: float = Field(0.55, ge=0.35, le=1.0)
    tint: int = Field(0, ge=0, le=len(_TINTS) - 1)


def _bowl_profile(p: WineGlassParams, z0: float, wall: float, n: int = 24) -> list[tuple[float, float]]:
    """Closed ``(r, z)`` profile of the bowl shell, starting and ending on the axis."""
    hb, rmax, zm = p.bowl_height, p.bowl_radius, p.widest_at * p.bowl_height
    zs = np.linspace(0.0, hb, n)

    def r_out(z):  # lower half-ellipse up to the widest point, then a straight taper to the mouth
        lower = rmax * np.sqrt(np.clip(1.0 - ((z - zm) / zm) ** 2, 0.0, 1.0))
        upper = rmax + (p.mouth_ratio * rmax - rmax) * (z - zm) / (hb - zm)
        return np.where(z <= zm, lower, upper)

    outer = [(float(r_out(z)), z0 + float(z)) for z in zs]
    z_floor = 0.35 * zm  # the bowl's solid bottom, where the stem enters
    zi = np.linspace(hb, z_floor, n)
    inner = [(float(r_out(z) - wall), z0 + float(z)) for z in zi]
    return [(0.0, z0), *outer[1:], *inner, (0.0, z0 + z_floor)]


@register("wine_glass", WineGlassParams, role="grasp_object", description="Stemmed wine glass.")
def wine_glass(p: WineGlassParams) -> AssetDesign:
    """A wine glass: a domed foot and a stem (convex) and a lathe bowl (CoACD)."""
    rb, tb, rs = p.base_radius, p.base_thickness, p.stem_radius
    base = revolve([(0.0, 0.0), (rb, 0.0), (rb, 0.6 * tb), (2.5 * rs, tb + 0.003), (0.0, tb + 0.003)], sections=48)
    z_bowl = tb + p.stem_length  # bottom of the bowl
    stem = cylinder(rs, p.stem_length + 0.006, center=[0, 0, tb + p.stem_length / 2], sections=20)
    bowl = revolve(_bowl_profile(p, z_bowl, p.wall), sections=48)
    bowl_col = revolve(_bowl_profile(p, z_bowl, max(p.wall, COLLISION_WALL), n=10), sections=COLLISION_SECTIONS)

    rgba = (*_TINTS[p.tint], p.opacity)
    meshes = [base, stem, bowl]
    visual = [VisualPart(m, rgba=rgba) for m in meshes]
    mass = GLASS_DENSITY * sum(m.volume for m in meshes)
    regions = {
        name: surface_region(m, [o for o in meshes if o is not m], pad=REGION_PAD)
        for name, m in zip(PARTS, meshes, strict=True)
    }
    zm = z_bowl + p.widest_at * p.bowl_height
    lower = (z_bowl, zm)
    regions["lower_bowl"] = Region(
        np.array([0.0, 0.0, sum(lower) / 2]), np.array([p.bowl_radius, p.bowl_radius, (lower[1] - lower[0]) / 2]),
        radius=REGION_PAD,
    )
    z_up = np.array([0.0, 0.0, 1.0])
    ann = Annotations(
        points={
            "base_center": np.zeros(3),
            "stem_center": np.array([0.0, 0.0, tb + p.stem_length / 2]),
            "stem_top": np.array([0.0, 0.0, z_bowl]),
            "bowl_center": np.array([0.0, 0.0, zm]),
            "rim_center": np.array([0.0, 0.0, z_bowl + p.bowl_height]),
        },
        axes={"up": z_up, "stem_axis": z_up},
        regions=regions,
        scalars={"stem_radius": rs, "bowl_radius": p.bowl_radius, "height": z_bowl + p.bowl_height},
    )
    collision = [
        CollisionPart(base, convex=True),
        CollisionPart(stem, convex=True),
        CollisionPart(bowl_col, convex=False),
    ]
    return AssetDesign(visual=visual, collision=collision, mass=mass, annotations=ann)
