"""Mug: a hollow cup with a D-shaped handle loop (the target of ``mug_on_tree``).

Object frame: z is the cup axis, the outer bottom centre is the origin, the
handle sticks out along +x and its loop lies in the xz plane (opening along y).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..primitives import (
    arc_points,
    box,
    concatenate,
    cylinder,
    difference,
    polyline_capsules,
    stripes_texture,
    with_cylindrical_uv,
)
from ..registry import AssetParams, register
from ..rest import pieces_com


class MugParams(AssetParams):
    radius: float = Field(0.040, ge=0.034, le=0.045, description="outer cup radius [m]")
    height: float = Field(0.095, ge=0.080, le=0.105, description="cup height [m]")
    wall: float = Field(0.004, ge=0.003, le=0.005, description="wall thickness [m]")
    handle_rod_radius: float = Field(0.005, ge=0.004, le=0.006, description="handle rod radius [m]")
    handle_gap: float = Field(0.027, ge=0.025, le=0.030, description="clear gap between cup wall and handle [m]")
    handle_top: float = Field(0.80, ge=0.75, le=0.85, description="upper handle attachment, fraction of height")
    handle_bottom: float = Field(0.30, ge=0.25, le=0.35, description="lower handle attachment, fraction of height")
    mass: float = Field(0.32, ge=0.25, le=0.40, description="mass [kg]")
    stripes: int = Field(6, ge=4, le=10, description="number of colour stripes on the cup")


def handle_arc(p: MugParams) -> tuple[np.ndarray, float, float, float]:
    """Handle centreline: circle centre ``(3,)`` in the xz plane, radius [m] and start/end angles [rad].

    The circle passes through the two attachment points on the outer wall and its
    innermost clearance to the wall is ``handle_gap``.
    """
    z_top, z_bot = p.handle_top * p.height, p.handle_bottom * p.height
    hz = 0.5 * (z_top - z_bot)
    reach = p.handle_gap + p.handle_rod_radius  # wall to centreline at the apex
    e = (reach**2 - hz**2) / (2 * reach)
    rho = reach - e
    center = np.array([p.radius + e, 0.0, 0.5 * (z_top + z_bot)])
    a_top = float(np.arctan2(hz, -e))
    return center, float(rho), a_top, -a_top


@register("mug", MugParams, role="goal_target")
def make_mug(p: MugParams) -> AssetDesign:
    """A striped ceramic mug with a handle loop."""
    if p.handle_bottom >= p.handle_top:
        raise ValueError("mug: handle_bottom must be below handle_top")
    R, H, w = p.radius, p.height, p.wall
    outer = cylinder(R, H, center=(0, 0, H / 2), sections=48)
    inner = cylinder(R - w, H, center=(0, 0, H / 2 + w), sections=48)
    cup = difference(outer, inner)
    c, rho, a0, a1 = handle_arc(p)
    arc = arc_points(c, rho, a0, a1, 10)
    # push both ends a little into the wall so the handle is attached
    arc[0, 0] -= p.handle_rod_radius
    arc[-1, 0] -= p.handle_rod_radius
    handle = polyline_capsules(arc, p.handle_rod_radius)
    tex = stripes_texture((0.93, 0.92, 0.88), (0.15, 0.35, 0.65), n=p.stripes, vertical=True)
    visual = [
        VisualPart(with_cylindrical_uv(cup), texture=tex),
        VisualPart(concatenate(handle), rgba=(0.93, 0.92, 0.88, 1.0)),
    ]

    # Collision: the cup wall as a ring of convex boxes, a floor disc, the handle as capsules.
    n_seg = 16
    seg_w = 2 * R * np.tan(np.pi / n_seg) * 1.02
    pieces = [cylinder(R, w, center=(0, 0, w / 2), sections=24)]
    for k in range(n_seg):
        a = 2 * np.pi * k / n_seg
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        pieces.append(box((w, seg_w, H), center=Rz @ np.array([R - w / 2, 0, H / 2]), R=Rz))
    pieces += handle
    com = pieces_com(pieces)

    ann = Annotations(
        points={
            "handle_center": np.array([R + p.handle_gap / 2, 0.0, c[2]]),
            "handle_arc_center": c,
            "handle_apex": c + np.array([rho, 0.0, 0.0]),
            "com": com,
            "rim_center": np.array([0.0, 0.0, H]),
        },
        axes={"handle_axis": np.array([0.0, 1.0, 0.0]), "cup_axis": np.array([0.0, 0.0, 1.0])},
        scalars={
            "handle_arc_radius": rho,
            "handle_arc_start": a0,
            "handle_arc_end": a1,
            "handle_rod_radius": p.handle_rod_radius,
            "handle_opening_half_width": p.handle_gap / 2,
            "handle_opening_half_height": 0.5 * (p.handle_top - p.handle_bottom) * H - p.handle_rod_radius,
            "radius": R,
            "height": H,
        },
    )
    return AssetDesign(
        visual=visual,
        collision=[CollisionPart(m, convex=True) for m in pieces],
        mass=p.mass,
        annotations=ann,
        rest_rotation=np.eye(3),
    )
