"""Wine bottle (goal target of ``bottle_on_rack`` and ``bottle_in_cell``): a lathe profile.

Object frame: the bottle axis is +z, the centre of the base is the origin.
The collision model is four convex solids of revolution (body, shoulder, neck,
lip) with ``SECTIONS`` facets; the body polygon has ``SECTIONS``-fold symmetry,
so turning the bottle about its axis by ``2 pi / SECTIONS`` maps it onto itself.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from .. import primitives as P
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..registry import AssetParams, register
from ..rest import pieces_com, stable_rest_rotation

SECTIONS = 32


class WineBottleParams(AssetParams):
    """Bordeaux-style bottle; lengths in [m], mass in [kg] (a full 0.75 l bottle is ~1.2 kg)."""

    body_radius: float = Field(0.037, ge=0.034, le=0.04, description="[m]")
    body_height: float = Field(0.18, ge=0.16, le=0.20, description="cylindrical part [m]")
    shoulder_height: float = Field(0.048, ge=0.04, le=0.055, description="[m]")
    neck_radius: float = Field(0.0135, ge=0.012, le=0.015, description="[m]")
    neck_length: float = Field(0.075, ge=0.06, le=0.085, description="[m]")
    lip_height: float = Field(0.006, ge=0.004, le=0.008, description="[m]")
    mass: float = Field(1.2, ge=0.9, le=1.4, description="[kg]")


def _shoulder_profile(R: float, r: float, z0: float, h: float, n: int = 10) -> np.ndarray:
    """``(r, z)`` points of a smooth shoulder from the body radius ``R`` down to the neck radius ``r``."""
    t = np.linspace(0.0, 1.0, n + 1)
    return np.stack([r + (R - r) * np.cos(0.5 * np.pi * t) ** 1.5, z0 + h * t], axis=1)


@register("wine_bottle", WineBottleParams, role="goal_target")
def wine_bottle(p: WineBottleParams) -> AssetDesign:
    """Dark glass bottle with a printed label and a foil capsule."""
    R, rn = p.body_radius, p.neck_radius
    z_sh = p.body_height
    z_neck = z_sh + p.shoulder_height
    z_lip = z_neck + p.neck_length
    z_top = z_lip + p.lip_height
    r_lip = rn + 0.0015
    shoulder = _shoulder_profile(R, rn, z_sh, p.shoulder_height)
    profile = np.vstack([[[0.0, 0.0], [R, 0.0], [R, z_sh]], shoulder[1:], [[rn, z_lip], [r_lip, z_lip],
                         [r_lip, z_top], [0.0, z_top]]])
    glass = P.revolve(profile, sections=64)
    z_l0, z_l1 = 0.3 * p.body_height, 0.8 * p.body_height
    label_ring = P.revolve([[0.0, z_l0], [R + 4e-4, z_l0], [R + 4e-4, z_l1], [0.0, z_l1]], sections=64)
    label_tex = P.stripes_texture((0.93, 0.89, 0.78), (0.55, 0.08, 0.12), n=6, vertical=True)
    label_tex[96:160] = (np.array([0.93, 0.89, 0.78]) * 255).astype(np.uint8)
    foil = P.revolve([[0.0, z_lip - 0.03], [rn + 6e-4, z_lip - 0.03], [rn + 6e-4, z_lip],
                      [r_lip + 6e-4, z_lip], [r_lip + 6e-4, z_top + 6e-4], [0.0, z_top + 6e-4]], sections=48)
    visual = [
        VisualPart(glass, rgba=(0.10, 0.22, 0.12, 1.0)),
        VisualPart(P.with_cylindrical_uv(label_ring), rgba=(0.93, 0.89, 0.78, 1.0), texture=label_tex),
        VisualPart(foil, rgba=(0.45, 0.05, 0.08, 1.0)),
    ]

    body = P.cylinder(R, z_sh, center=(0.0, 0.0, z_sh / 2), sections=SECTIONS)
    sh = P.revolve(np.vstack([[[0.0, z_sh]], shoulder, [[0.0, z_neck]]]), sections=SECTIONS).convex_hull
    neck = P.cylinder(rn, p.neck_length, center=(0.0, 0.0, z_neck + p.neck_length / 2), sections=SECTIONS)
    lip = P.cylinder(r_lip, p.lip_height, center=(0.0, 0.0, z_lip + p.lip_height / 2), sections=SECTIONS)
    pieces = [body, sh, neck, lip]
    ann = Annotations(
        points={"base": np.zeros(3), "top": np.array([0.0, 0.0, z_top]),
                "body_center": np.array([0.0, 0.0, z_sh / 2]), "com": pieces_com(pieces)},
        # The label's stripes run round the bottle (constant along u), so the look is
        # rotationally symmetric about the axis.
        axes={"bottle_axis": np.array([0.0, 0.0, 1.0]), "symmetry_axis": np.array([0.0, 0.0, 1.0])},
        # body_radius is the polygon's circumradius, body_apothem the distance to its facets.
        scalars={"body_radius": R, "body_apothem": R * np.cos(np.pi / SECTIONS), "body_height": z_sh,
                 "length": z_top, "sections": float(SECTIONS), "symmetry_order": 0.0},
    )
    return AssetDesign(
        visual=visual, collision=[CollisionPart(m, convex=True) for m in pieces], mass=p.mass,
        annotations=ann, rest_rotation=stable_rest_rotation(pieces, ann.axes["bottle_axis"], horizontal=True),
    )
