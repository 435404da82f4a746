"""Cordless power drill: motor housing with chuck, pistol-grip handle with trigger, battery pack.

Object frame: z up, +x along the drill axis towards the chuck, origin under the
bottom of the handle on the battery's base plane (the lowest point is at z = 0).
The drill stands on its battery pack (``rest_rotation = I``). Visual parts, in
order (``PARTS``): body (motor housing), chuck, handle, trigger, battery.
"""

from __future__ import annotations

import numpy as np
import trimesh
from pydantic import Field

from ...geometry.se3 import make_T, rot_y
from ..asset import Annotations, AssetDesign, CollisionPart, Region, VisualPart
from ..mesh_asset import surface_region
from ..primitives import box, noise_texture, revolve, with_box_uv
from ..registry import AssetParams, register

PARTS = ("body", "chuck", "handle", "trigger", "battery")
REGION_PAD = 0.002  # [m]

_BODY_COLOURS = (
    (0.95, 0.75, 0.10),  # yellow
    (0.75, 0.10, 0.10),  # red
    (0.05, 0.55, 0.60),  # teal
    (0.15, 0.45, 0.25),  # green
)
_DARK = (0.10, 0.10, 0.11)
_STEEL = (0.62, 0.63, 0.66)


class PowerDrillParams(AssetParams):
    """Drill dimensions [m], handle rake [deg] and total mass [kg].

    The mass is a parameter rather than volume x density: a drill's weight is set
    by its motor and battery cells, not by its plastic housing volume.
    """

    body_length: float = Field(0.18, ge=0.15, le=0.21)
    body_radius: float = Field(0.030, ge=0.026, le=0.034)
    body_rear: float = Field(0.32, ge=0.25, le=0.40)  # fraction of the body behind the handle
    chuck_length: float = Field(0.05, ge=0.04, le=0.06)
    chuck_radius: float = Field(0.016, ge=0.013, le=0.019)
    handle_length: float = Field(0.105, ge=0.09, le=0.12)  # exposed grip, along its axis
    grip_depth: float = Field(0.043, ge=0.038, le=0.048)  # front-to-back
    grip_width: float = Field(0.033, ge=0.030, le=0.036)
    handle_rake: float = Field(14.0, ge=6.0, le=20.0)  # top of the grip leans forward [deg]
    trigger_length: float = Field(0.022, ge=0.018, le=0.026)
    trigger_depth: float = Field(0.012, ge=0.010, le=0.015)
    battery_length: float = Field(0.10, ge=0.09, le=0.115)
    battery_width: float = Field(0.072, ge=0.065, le=0.08)
    battery_height: float = Field(0.055, ge=0.045, le=0.065)
    mass: float = Field(1.5, ge=1.2, le=1.8)
    palette: int = Field(0, ge=0, le=len(_BODY_COLOURS) - 1)


def _elliptic_prism(p0: np.ndarray, axes: np.ndarray, half_x: float, half_y: float, length: float) -> trimesh.Trimesh:
    """Elliptical cylinder from ``p0`` along ``axes[:, 2]`` with semi-axes along ``axes[:, 0:2]``."""
    m = trimesh.creation.cylinder(radius=1.0, height=length, sections=32)
    m.apply_scale([half_x, half_y, 1.0])
    m.apply_transform(make_T(axes, p0 + axes[:, 2] * length / 2))
    return m


@register("power_drill", PowerDrillParams, role="grasp_object", description="Pistol-grip cordless drill.")
def power_drill(p: PowerDrillParams) -> AssetDesign:
    """A drill assembled from convex pieces, each its own visual part and collision piece."""
    th = np.deg2rad(p.handle_rake)
    a = np.array([np.sin(th), 0.0, np.cos(th)])  # grip axis, upwards
    f = np.array([np.cos(th), 0.0, -np.sin(th)])  # grip front normal (towards the trigger)
    y = np.array([0.0, 1.0, 0.0])
    R_grip = np.stack([f, y, a], axis=1)
    bh = p.battery_height
    pb = np.array([0.0, 0.0, bh])  # grip axis meets the battery top
    p_top = pb + p.handle_length * a  # where the exposed grip meets the housing
    zc = p_top[2] + p.body_radius  # drill axis height: housing bottom touches the grip top
    x_h = p_top[0] + (zc - p_top[2]) * np.tan(th)  # grip axis meets the drill axis
    x_rear, x_front = x_h - p.body_rear * p.body_length, x_h + (1 - p.body_rear) * p.body_length

    # Housing: a cylinder with a hemispherical rear cap (convex hull of both).
    Rb = p.body_radius
    cyl = trimesh.creation.cylinder(radius=Rb, height=x_front - x_rear - Rb, sections=40)
    cyl.apply_transform(make_T(rot_y(np.pi / 2), [(x_rear + Rb + x_front) / 2, 0.0, zc]))
    cap = trimesh.creation.icosphere(subdivisions=2, radius=Rb).apply_translation([x_rear + Rb, 0.0, zc])
    body = trimesh.convex.convex_hull(np.vstack([cyl.vertices, cap.vertices]))
    # Chuck: a frustum along +x, sunk 3 mm into the housing front.
    rc, lc = p.chuck_radius, p.chuck_length
    chuck = revolve([(0.0, 0.0), (rc, 0.0), (rc, 0.4 * lc), (0.72 * rc, lc), (0.0, lc)], sections=32)
    chuck.apply_transform(make_T(rot_y(np.pi / 2), [x_front - 0.003, 0.0, zc]))
    # Grip: an elliptical prism from 15 mm inside the battery up to the drill axis.
    sink = 0.015
    grip_len = p.handle_length + sink + (zc - p_top[2]) / np.cos(th)
    handle = _elliptic_prism(pb - sink * a, R_grip, p.grip_depth / 2, p.grip_width / 2, grip_len)
    # Trigger: a block on the front of the grip just below the housing, sunk 1 mm.
    tw = 0.4 * p.grip_width
    s_t = p.handle_length - p.trigger_length / 2 - 0.004
    t_center = pb + s_t * a + f * (p.grip_depth / 2 + p.trigger_depth / 2 - 0.001)
    trigger = box([p.trigger_depth, tw, p.trigger_length], center=t_center, R=R_grip)
    # Battery: a box under the grip, extending forward under the housing.
    bx = 0.2 * p.battery_length
    battery = box([p.battery_length, p.battery_width, bh], center=[bx, 0.0, bh / 2])

    meshes = [body, chuck, handle, trigger, battery]
    colour = _BODY_COLOURS[p.palette]
    visual = [
        VisualPart(body, rgba=(*colour, 1.0)),
        VisualPart(chuck, rgba=(*_STEEL, 1.0)),
        VisualPart(with_box_uv(handle, scale=12.0), texture=noise_texture(_DARK, amplitude=0.5, seed=p.palette)),
        VisualPart(trigger, rgba=(*_DARK, 1.0)),
        VisualPart(battery, rgba=(*_DARK, 1.0)),
    ]
    regions = {
        name: surface_region(m, [o for o in meshes if o is not m], pad=REGION_PAD)
        for name, m in zip(("body", "chuck", "handle", "trigger", "battery"), meshes, strict=True)
    }
    # The trigger's region is its exposed block, known exactly: no sampling needed.
    regions["trigger"] = Region(t_center, np.array([p.trigger_depth, tw, p.trigger_length]) / 2, R_grip, REGION_PAD)
    ann = Annotations(
        points={
            "trigger_center": t_center + f * p.trigger_depth / 2,  # on the trigger's front face
            "grip_center": pb + a * p.handle_length / 2,
            "chuck_tip": np.array([x_front - 0.003 + lc, 0.0, zc]),
            "battery_center": np.array([bx, 0.0, bh / 2]),
        },
        axes={
            "up": np.array([0.0, 0.0, 1.0]),
            "drill_axis": np.array([1.0, 0.0, 0.0]),
            "grip_axis": a,
            "trigger_press": -f,
        },
        regions=regions,
        scalars={"grip_depth": p.grip_depth, "grip_width": p.grip_width},
    )
    return AssetDesign(
        visual=visual,
        collision=[CollisionPart(m, convex=True) for m in meshes],
        mass=p.mass,
        annotations=ann,
    )
