"""Trigger sprayer: an oval bottle, a neck to wrap the hand round, a sprayer head and a trigger lever.

Object frame: z up along the neck axis, +x the spray direction, origin at the
centre of the footprint (lowest point at z = 0); the bottle stands upright
(``rest_rotation = I``). Visual parts, in order (``PARTS``): body, neck, head,
nozzle, trigger. The trigger hangs under the front of the head, a finger's gap in
front of the neck.
"""

from __future__ import annotations

import numpy as np
import trimesh
from pydantic import Field

from ...geometry.se3 import rot_y
from ..asset import Annotations, AssetDesign, CollisionPart, Region, VisualPart
from ..mesh_asset import surface_region
from ..primitives import arc_points, box, cylinder, revolve
from ..registry import AssetParams, register

PARTS = ("body", "neck", "head", "nozzle", "trigger")
REGION_PAD = 0.002  # [m]
LIQUID_DENSITY = 1000.0  # [kg/m^3]
HDPE_DENSITY = 950.0  # [kg/m^3] bottle wall material

_PALETTES = (  # body, sprayer
    ((0.20, 0.45, 0.85), (0.95, 0.95, 0.95)),
    ((0.95, 0.95, 0.95), (0.85, 0.15, 0.15)),
    ((0.35, 0.75, 0.35), (0.15, 0.15, 0.15)),
    ((0.95, 0.80, 0.20), (0.10, 0.30, 0.70)),
)


class TriggerSprayerParams(AssetParams):
    """Sprayer dimensions [m], trigger tilt [deg], fill fraction and sprayer mass [kg]."""

    body_half_width: float = Field(0.043, ge=0.040, le=0.046)  # along x
    body_aspect: float = Field(0.62, ge=0.55, le=0.70)  # y half width / x half width
    body_height: float = Field(0.17, ge=0.15, le=0.19)
    shoulder_height: float = Field(0.028, ge=0.020, le=0.035)
    neck_radius: float = Field(0.015, ge=0.013, le=0.017)
    neck_height: float = Field(0.052, ge=0.045, le=0.060)
    head_length: float = Field(0.085, ge=0.075, le=0.095)
    head_width: float = Field(0.030, ge=0.026, le=0.034)
    head_height: float = Field(0.031, ge=0.026, le=0.036)
    trigger_length: float = Field(0.034, ge=0.028, le=0.040)
    trigger_gap: float = Field(0.013, ge=0.010, le=0.016)  # between neck and trigger
    trigger_tilt: float = Field(6.0, ge=0.0, le=12.0)  # bottom of the lever leans forward [deg]
    wall: float = Field(0.0008, ge=0.0006, le=0.0010)
    fill: float = Field(0.7, ge=0.6, le=0.8)
    sprayer_mass: float = Field(0.05, ge=0.04, le=0.06)
    palette: int = Field(0, ge=0, le=len(_PALETTES) - 1)


@register("trigger_sprayer", TriggerSprayerParams, role="grasp_object",
          description="Oval bottle with a trigger spray head.")
def trigger_sprayer(p: TriggerSprayerParams) -> AssetDesign:
    """A trigger sprayer assembled from convex pieces (each a visual part and a collision piece)."""
    a, H, sh, rn = p.body_half_width, p.body_height, p.shoulder_height, p.neck_radius
    rc = 0.006  # bottom corner rounding [m]
    corner = arc_points([a - rc, 0.0, rc], rc, -np.pi / 2, 0.0, 4, u=(1, 0, 0), v=(0, 0, 1))[:, [0, 2]]
    t = np.linspace(0.0, np.pi / 2, 8)
    r_top = rn / p.body_aspect + 0.002  # the neck must sit on the shoulder after the y squash
    shoulder = np.stack([r_top + (a - r_top) * np.cos(t), H + sh * np.sin(t)], axis=1)
    body = revolve([(0.0, 0.0), *corner, *shoulder, (0.0, H + sh)], sections=48)
    body.apply_scale([1.0, p.body_aspect, 1.0])  # oval cross-section, still convex
    zn0 = H + sh - 0.003
    zt = zn0 + p.neck_height  # top of the neck, bottom of the head
    neck = cylinder(rn, p.neck_height + 0.002, center=[0, 0, zn0 + (p.neck_height + 0.002) / 2])
    x_rear = -(rn + 0.006)
    x_front = x_rear + p.head_length
    hh = p.head_height
    # Head: a shroud tapering towards the nozzle (hull of a tall rear and a low front section).
    rear = box([0.002, p.head_width, hh], center=[x_rear + 0.001, 0, zt - 0.002 + hh / 2]).vertices
    front = box([0.002, 0.8 * p.head_width, 0.65 * hh],
                center=[x_front - 0.001, 0, zt - 0.002 + 0.65 * hh / 2]).vertices
    head = trimesh.convex.convex_hull(np.vstack([rear, front]))
    z_noz = zt - 0.002 + 0.33 * hh
    nozzle = cylinder(0.0065, 0.012, center=[x_front + 0.004, 0, z_noz], R=rot_y(np.pi / 2), sections=20)
    # Trigger lever, hanging from under the head.
    R_t = rot_y(-np.deg2rad(p.trigger_tilt))  # local z: lever axis (up), local x: its front normal
    td, tw, tl = 0.008, 0.55 * p.head_width, p.trigger_length
    top = np.array([rn + p.trigger_gap + td / 2, 0.0, zt + 0.003])
    t_center = top - R_t[:, 2] * tl / 2
    trigger = box([td, tw, tl], center=t_center, R=R_t)

    meshes = [body, neck, head, nozzle, trigger]
    c_body, c_spray = _PALETTES[p.palette]
    visual = [
        VisualPart(body, rgba=(*c_body, 1.0)),
        VisualPart(neck, rgba=(*c_spray, 1.0)),
        VisualPart(head, rgba=(*c_spray, 1.0)),
        VisualPart(nozzle, rgba=(*c_spray, 1.0)),
        VisualPart(trigger, rgba=(*c_spray, 1.0)),
    ]
    mass = p.fill * LIQUID_DENSITY * body.volume + HDPE_DENSITY * p.wall * body.area + p.sprayer_mass
    regions = {
        name: surface_region(m, [o for o in meshes if o is not m], pad=REGION_PAD)
        for name, m in zip(PARTS, meshes, strict=True)
    }
    # The exposed lever is the whole box below the head; its region is exact.
    exposed = tl - 0.003 - 0.002
    regions["trigger"] = Region(
        t_center - R_t[:, 2] * (tl - exposed) / 2, np.array([td, tw, exposed]) / 2, R_t, REGION_PAD
    )
    regions["neck_grip"] = regions.pop("neck")
    ann = Annotations(
        points={
            "trigger_center": t_center + R_t[:, 0] * td / 2 - R_t[:, 2] * 0.15 * tl,  # where the finger pulls
            "grip_center": np.array([0.0, 0.0, zn0 + p.neck_height / 2]),
            "nozzle_tip": np.array([x_front + 0.010, 0.0, z_noz]),
            "body_center": np.array([0.0, 0.0, H / 2]),
        },
        axes={
            "up": np.array([0.0, 0.0, 1.0]),
            "grip_axis": np.array([0.0, 0.0, 1.0]),
            "trigger_press": -R_t[:, 0],
            "spray_direction": np.array([1.0, 0.0, 0.0]),
        },
        regions=regions,
        scalars={"neck_radius": rn, "trigger_gap": p.trigger_gap},
    )
    collision = [CollisionPart(m, convex=True) for m in meshes]
    return AssetDesign(visual=visual, collision=collision, mass=mass, annotations=ann)
