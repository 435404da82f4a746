"""Pump spray bottle: a round bottle with a collar, a pump stem and a pump head whose top is the button.

Object frame: z up along the bottle axis, +x the spray direction (the nozzle),
origin at the centre of the footprint (lowest point at z = 0); the bottle stands
upright (``rest_rotation = I``). Visual parts, in order (``PARTS``): body, collar,
stem, pump head (the button the index finger presses), nozzle.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ...geometry.se3 import rot_y
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..mesh_asset import surface_region
from ..primitives import arc_points, cylinder, revolve, stripes_texture, with_cylindrical_uv
from ..registry import AssetParams, register

PARTS = ("body", "collar", "stem", "pump_head", "nozzle")
REGION_PAD = 0.002  # [m]
LIQUID_DENSITY = 1000.0  # [kg/m^3] water-based contents
PET_DENSITY = 1380.0  # [kg/m^3] bottle wall material

_PALETTES = (
    ((0.92, 0.92, 0.95), (0.20, 0.45, 0.80), (0.95, 0.95, 0.95)),  # body, label band, pump
    ((0.85, 0.30, 0.55), (0.98, 0.90, 0.95), (0.15, 0.15, 0.15)),
    ((0.30, 0.65, 0.40), (0.95, 0.95, 0.85), (0.95, 0.95, 0.95)),
    ((0.95, 0.85, 0.55), (0.60, 0.30, 0.10), (0.20, 0.20, 0.22)),
)


class SprayBottleParams(AssetParams):
    """Bottle dimensions [m], fill fraction and pump mass [kg]."""

    body_radius: float = Field(0.033, ge=0.030, le=0.036)
    body_height: float = Field(0.15, ge=0.13, le=0.165)
    shoulder_height: float = Field(0.022, ge=0.015, le=0.030)
    neck_radius: float = Field(0.013, ge=0.011, le=0.015)
    collar_height: float = Field(0.015, ge=0.012, le=0.018)
    stem_height: float = Field(0.009, ge=0.006, le=0.012)
    head_radius: float = Field(0.014, ge=0.012, le=0.016)
    head_height: float = Field(0.017, ge=0.014, le=0.020)
    nozzle_length: float = Field(0.009, ge=0.006, le=0.012)
    wall: float = Field(0.0006, ge=0.0004, le=0.0008)
    fill: float = Field(0.8, ge=0.7, le=0.9)
    pump_mass: float = Field(0.02, ge=0.015, le=0.03)
    palette: int = Field(0, ge=0, le=len(_PALETTES) - 1)
    label_bands: int = Field(3, ge=1, le=6)


@register("spray_bottle", SprayBottleParams, role="grasp_object", description="Round bottle with a pump spray head.")
def spray_bottle(p: SprayBottleParams) -> AssetDesign:
    """A pump spray bottle: revolved convex body, cylindrical collar/stem/head, side nozzle."""
    R, H, sh = p.body_radius, p.body_height, p.shoulder_height
    rn = p.neck_radius
    rc = 0.004  # bottom corner rounding [m]
    corner = arc_points([R - rc, 0.0, rc], rc, -np.pi / 2, 0.0, 4, u=(1, 0, 0), v=(0, 0, 1))[:, [0, 2]]
    t = np.linspace(0.0, np.pi / 2, 8)
    shoulder = np.stack([rn + 0.002 + (R - rn - 0.002) * np.cos(t), H + sh * np.sin(t)], axis=1)
    body = revolve([(0.0, 0.0), *corner, *shoulder, (0.0, H + sh)], sections=48)
    z0 = H + sh - 0.002
    collar = cylinder(rn + 0.003, p.collar_height + 0.002, center=[0, 0, z0 + (p.collar_height + 0.002) / 2])
    z1 = z0 + p.collar_height + 0.002
    stem = cylinder(0.0045, p.stem_height + 0.004, center=[0, 0, z1 - 0.002 + (p.stem_height + 0.004) / 2], sections=20)
    z2 = z1 + p.stem_height
    head = cylinder(p.head_radius, p.head_height, center=[0, 0, z2 + p.head_height / 2])
    z_noz = z2 + 0.55 * p.head_height
    nl = p.nozzle_length + 0.002
    nozzle = cylinder(0.0028, nl, center=[p.head_radius - 0.002 + nl / 2, 0, z_noz], R=rot_y(np.pi / 2), sections=16)

    c_body, c_label, c_pump = _PALETTES[p.palette]
    meshes = [body, collar, stem, head, nozzle]
    visual = [
        VisualPart(with_cylindrical_uv(body), texture=stripes_texture(c_body, c_label, n=2 * p.label_bands + 1)),
        VisualPart(collar, rgba=(*c_pump, 1.0)),
        VisualPart(stem, rgba=(0.9, 0.9, 0.9, 1.0)),
        VisualPart(head, rgba=(*c_pump, 1.0)),
        VisualPart(nozzle, rgba=(*c_pump, 1.0)),
    ]
    mass = p.fill * LIQUID_DENSITY * body.volume + PET_DENSITY * p.wall * body.area + p.pump_mass
    regions = {
        name: surface_region(m, [o for o in meshes if o is not m], pad=REGION_PAD)
        for name, m in zip(PARTS, meshes, strict=True)
    }
    regions["pump_button"] = regions.pop("pump_head")
    regions["neck"] = regions.pop("collar")
    del regions["stem"]  # hidden between collar and head; not a grasp target
    z_up = np.array([0.0, 0.0, 1.0])
    ann = Annotations(
        points={
            "button_center": np.array([0.0, 0.0, z2 + p.head_height]),
            "nozzle_tip": np.array([p.head_radius - 0.002 + nl, 0.0, z_noz]),
            "body_center": np.array([0.0, 0.0, H / 2]),
        },
        axes={"up": z_up, "bottle_axis": z_up, "press_direction": -z_up, "spray_direction": np.array([1.0, 0, 0])},
        regions=regions,
        scalars={"body_radius": R, "height": float(z2 + p.head_height)},
    )
    collision = [CollisionPart(m, convex=True) for m in meshes]
    return AssetDesign(visual=visual, collision=collision, mass=mass, annotations=ann)
