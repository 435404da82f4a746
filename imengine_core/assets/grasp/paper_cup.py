"""Paper cup: a tapered, open, thin-walled cup with a rolled rim and a recessed base.

Object frame: z up along the cup axis, origin at the centre of the footprint
(the lowest point is at z = 0); the cup rests upright (``rest_rotation = I``).
Visual parts, in order (``PARTS``): the cup body (wall, skirt and bottom) and the
rolled rim.
"""

from __future__ import annotations

import numpy as np
import trimesh
from pydantic import Field

from ..asset import Annotations, AssetDesign, CollisionPart, Region, VisualPart
from ..primitives import revolve, stripes_texture, with_cylindrical_uv
from ..registry import AssetParams, register

PARTS = ("body", "rim")
REGION_PAD = 0.002  # [m] margin of the functional regions around their surface
# The collision wall is thicker than the paper: CoACD and MuJoCo's contact handle
# a 3 mm shell robustly, a 1 mm one poorly. The outer surface is unchanged.
COLLISION_WALL = 0.003  # [m]

_PALETTES = (
    ((0.95, 0.95, 0.93), (0.80, 0.15, 0.12)),  # white / red
    ((0.96, 0.94, 0.88), (0.15, 0.35, 0.70)),  # cream / blue
    ((0.92, 0.92, 0.92), (0.20, 0.55, 0.30)),  # white / green
    ((0.55, 0.38, 0.24), (0.93, 0.88, 0.78)),  # kraft / beige
)


class PaperCupParams(AssetParams):
    """Paper cup dimensions [m] and paper areal density [kg/m^2]."""

    bottom_radius: float = Field(0.026, ge=0.022, le=0.031)
    top_radius: float = Field(0.040, ge=0.034, le=0.045)
    height: float = Field(0.095, ge=0.075, le=0.115)
    wall: float = Field(0.0008, ge=0.0006, le=0.0012)
    rim_radius: float = Field(0.0016, ge=0.0012, le=0.0020)
    base_recess: float = Field(0.005, ge=0.003, le=0.008)
    paper_areal_density: float = Field(0.42, ge=0.36, le=0.48)  # cupstock + PE coating
    palette: int = Field(0, ge=0, le=len(_PALETTES) - 1)
    stripes: int = Field(8, ge=4, le=12)


def _band(z0: float, z1: float, r: float, pad: float) -> Region:
    """An axis-aligned box around the height band ``[z0, z1]`` of a body of radius ``r``."""
    return Region(np.array([0.0, 0.0, (z0 + z1) / 2]), np.array([r, r, (z1 - z0) / 2]), radius=pad)


@register("paper_cup", PaperCupParams, role="grasp_object", description="Tapered open paper cup with a rolled rim.")
def paper_cup(p: PaperCupParams) -> AssetDesign:
    """A paper cup: a revolved thin wall, a recessed bottom disc and a torus rim."""
    rb, rt, h, w, rr, rec = p.bottom_radius, p.top_radius, p.height, p.wall, p.rim_radius, p.base_recess
    hw = h - rr  # height of the wall's top edge (the rim's centre line)

    def ro(z: float) -> float:  # outer radius of the wall at height z
        return rb + (rt - rb) * z / h

    zb = rec + 1.5 * w  # top of the bottom disc
    profile = [
        (0.0, rec), (ro(rec) - w, rec), (ro(0.0) - w, 0.0), (ro(0.0), 0.0),
        (ro(hw), hw), (ro(hw) - w, hw), (ro(zb) - w, zb), (0.0, zb),
    ]
    body = revolve(profile, sections=64)
    rim = trimesh.creation.torus(ro(hw) - w / 2, rr, major_sections=64, minor_sections=12)
    rim.apply_translation([0.0, 0.0, hw])
    c0, c1 = _PALETTES[p.palette]
    visual = [
        VisualPart(with_cylindrical_uv(body), texture=stripes_texture(c0, c1, n=2 * p.stripes, vertical=True)),
        VisualPart(rim, rgba=(*c0, 1.0)),
    ]
    wc = COLLISION_WALL
    r_top = ro(hw) - w / 2 + rr
    shell = revolve(
        [(0.0, 0.0), (ro(0.0), 0.0), (r_top, h), (r_top - wc, h), (ro(wc) - wc, wc), (0.0, wc)], sections=24
    )
    # Sheet area is half the closed shell's area (inner + outer face); the rim is a rolled strip.
    mass = p.paper_areal_density * (body.area / 2 + rim.area / 2)
    z_up = np.array([0.0, 0.0, 1.0])
    z_body0, z_upper0 = zb + 0.004, 0.6 * h
    ann = Annotations(
        points={
            "base_center": np.zeros(3),
            "body_center": np.array([0.0, 0.0, h / 2]),
            "rim_center": np.array([0.0, 0.0, h]),
        },
        axes={"up": z_up, "cup_axis": z_up},
        regions={
            "base": _band(0.0, z_body0, ro(z_body0), REGION_PAD),
            "body": _band(z_body0, hw - rr, ro(hw - rr), REGION_PAD),
            "upper_body": _band(z_upper0, h, r_top, REGION_PAD),
            "rim": _band(hw - rr, h, r_top, REGION_PAD),
        },
        scalars={"top_radius": r_top, "bottom_radius": rb, "height": h, "wall": w},
    )
    return AssetDesign(visual=visual, collision=[CollisionPart(shell, convex=False)], mass=mass, annotations=ann)
