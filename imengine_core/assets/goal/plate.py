"""Plate: a round dinner plate with a foot, a sloped well and a rim (target of ``plate_in_rack``).

Object frame: z is the plate's axis (up when it lies flat), the origin is the
centre of the underside (foot plane z = 0).
"""

from __future__ import annotations

import numpy as np
import trimesh
from pydantic import Field

from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..primitives import revolve
from ..registry import AssetParams, register


class PlateParams(AssetParams):
    radius: float = Field(0.11, ge=0.09, le=0.13, description="rim radius [m]")
    height: float = Field(0.02, ge=0.015, le=0.025, description="foot to rim top [m]")
    foot_fraction: float = Field(0.55, ge=0.45, le=0.62, description="foot radius / rim radius")
    thickness: float = Field(0.004, ge=0.003, le=0.006, description="ceramic thickness [m]")
    mass: float = Field(0.45, ge=0.30, le=0.65, description="mass [kg]")
    r: float = Field(0.95, ge=0.0, le=1.0, description="colour red [0-1]")
    g: float = Field(0.95, ge=0.0, le=1.0, description="colour green [0-1]")
    b: float = Field(0.92, ge=0.0, le=1.0, description="colour blue [0-1]")


def plate_profile(p: PlateParams) -> np.ndarray:
    """Closed ``(r, z)`` profile [m] of the plate's cross-section, from axis to axis."""
    R, h, t = p.radius, p.height, p.thickness
    rf = p.foot_fraction * R
    return np.array([(0.0, 0.0), (rf, 0.0), (R, h - t), (R, h), (R - t, h), (rf - t, t), (0.0, t)])


@register("plate", PlateParams, role="goal_target")
def make_plate(p: PlateParams) -> AssetDesign:
    """A plain-coloured ceramic plate."""
    solid = revolve(plate_profile(p), sections=64)
    if solid.volume < 0:
        solid.invert()
    # The underside of a plate is convex, so its convex hull is exact there; the hull
    # only fills the shallow well on top (a flat "lid" at the rim), which is the side
    # that faces away from the rail the plate leans on (see rel_plate_in_rack).
    hull = trimesh.convex.convex_hull(solid.vertices)
    R, h = p.radius, p.height
    ann = Annotations(
        points={"center": np.array([0.0, 0.0, h / 2]), "rim_center": np.array([0.0, 0.0, h]),
                "com": np.asarray(hull.center_mass)},
        # Plain colour on a surface of revolution: turning about the normal changes nothing visible.
        axes={"normal": np.array([0.0, 0.0, 1.0]), "symmetry_axis": np.array([0.0, 0.0, 1.0])},
        scalars={"rim_radius": R, "height": h, "foot_radius": p.foot_fraction * R, "symmetry_order": 0.0},
    )
    return AssetDesign(
        visual=[VisualPart(solid, rgba=(p.r, p.g, p.b, 1.0))],
        collision=[CollisionPart(hull, convex=True)],
        mass=p.mass,
        annotations=ann,
        rest_rotation=np.eye(3),
    )
