"""Scissors (goal target of ``scissors_on_bar``): two blades and two finger loops, closed.

Object frame: the scissors lie flat with their underside on z = 0, the pivot
screw on the z axis, the blades along +x and the finger loops at -x on either
side of the x axis (``loop_a`` at +y, ``loop_b`` at -y). Each loop is a ring of
``LOOP_SIDES`` convex prisms, so its hole is a regular polygon whose vertices
lie on the circle of radius ``loop_inner_radius``.
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import ArrayLike
from pydantic import Field

from .. import primitives as P
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..registry import AssetParams, register
from ..rest import pieces_com

LOOP_SIDES = 16


class ScissorsParams(AssetParams):
    """Household scissors; lengths in [m], mass in [kg]."""

    length: float = Field(0.17, ge=0.14, le=0.20, description="blade tip to the back of the loops [m]")
    blade_fraction: float = Field(0.55, ge=0.5, le=0.6, description="blade length / total length")
    blade_width: float = Field(0.016, ge=0.012, le=0.02, description="width of the closed blades at the pivot [m]")
    blade_thickness: float = Field(0.002, ge=0.0015, le=0.0025, description="[m]")
    loop_inner_radius: float = Field(0.0105, ge=0.009, le=0.012, description="finger-hole radius [m]")
    loop_width: float = Field(0.005, ge=0.004, le=0.006, description="radial width of the loop band [m]")
    thickness: float = Field(0.006, ge=0.005, le=0.007, description="handle thickness [m]")
    mass: float = Field(0.08, ge=0.05, le=0.12, description="[kg]")


def _prism(xy: ArrayLike, z0: float, z1: float) -> trimesh.Trimesh:
    """Convex prism over the hull of 2D points ``(N, 2)`` between heights ``z0`` and ``z1``."""
    pts = np.asarray(xy, float)
    v = np.vstack([np.c_[pts, np.full(len(pts), z0)], np.c_[pts, np.full(len(pts), z1)]])
    return trimesh.convex.convex_hull(v)


def ring_prisms(center_xy, r_in: float, r_out: float, z0: float, z1: float, n: int = LOOP_SIDES, phase: float = 0.0):
    """``n`` convex prisms forming a flat ring; inner vertices at ``phase + 2 pi k / n`` on radius ``r_in``."""
    c = np.asarray(center_xy, float)
    out = []
    for k in range(n):
        a = phase + 2 * np.pi * np.array([k, k + 1]) / n
        u = np.stack([np.cos(a), np.sin(a)], axis=1)
        out.append(_prism(np.vstack([c + r_in * u, c + r_out * u]), z0, z1))
    return out


@register("scissors", ScissorsParams, role="goal_target")
def scissors(p: ScissorsParams) -> AssetDesign:
    """Closed scissors lying flat: steel blades, plastic finger loops."""
    Lb = p.length * p.blade_fraction
    Lh = p.length - Lb
    r_in, r_out = p.loop_inner_radius, p.loop_inner_radius + p.loop_width
    cx = -(Lh - r_out)
    cy = r_out + 0.002
    h, tb, bw = p.thickness, p.blade_thickness, p.blade_width

    blades = [
        _prism([[-0.012, 0.0], [Lb, 0.0], [Lb, s * 0.0008], [0.25 * Lb, s * bw / 2], [-0.012, s * bw / 2]], 0.0, tb)
        for s in (1.0, -1.0)
    ]
    loops, shanks = [], []
    for s in (1.0, -1.0):
        c = np.array([cx, s * cy])
        loops += ring_prisms(c, r_in, r_out, 0.0, h)
        # Shank from the loop's outer edge (towards the pivot) to the pivot boss.
        d = np.array([0.0, 0.0]) - c
        d /= np.linalg.norm(d)
        q = c + r_out * d
        nrm = np.array([-d[1], d[0]]) * p.loop_width / 2
        shanks.append(_prism([q + nrm, q - nrm, [-0.004, s * 0.004], [-0.004, s * 0.0005]], 0.0, h))
    boss = P.cylinder(0.006, h, center=(0.0, 0.0, h / 2), sections=16)
    handles = loops + shanks + [boss]

    plastic = P.stripes_texture((0.85, 0.30, 0.10), (0.75, 0.22, 0.08), n=12)
    visual = [
        VisualPart(P.concatenate(blades), rgba=(0.78, 0.79, 0.81, 1.0)),
        VisualPart(P.with_box_uv(P.concatenate(handles), scale=20.0),
                   rgba=(0.85, 0.30, 0.10, 1.0), texture=plastic),
        VisualPart(P.cylinder(0.0025, h + 0.001, center=(0.0, 0.0, h / 2 + 0.0005), sections=16),
                   rgba=(0.3, 0.3, 0.32, 1.0)),
    ]
    pieces = blades + handles
    ann = Annotations(
        points={"loop_a_center": np.array([cx, cy, h / 2]), "loop_b_center": np.array([cx, -cy, h / 2]),
                "pivot": np.array([0.0, 0.0, h / 2]), "blade_tip": np.array([Lb, 0.0, tb / 2]),
                "com": pieces_com(pieces)},
        axes={"loop_normal": np.array([0.0, 0.0, 1.0]), "blade_axis": np.array([1.0, 0.0, 0.0])},
        scalars={"loop_inner_radius": r_in, "loop_sides": float(LOOP_SIDES), "loop_phase": 0.0,
                 "loop_thickness": h},
    )
    return AssetDesign(
        visual=visual, collision=[CollisionPart(m, convex=True) for m in pieces], mass=p.mass,
        annotations=ann, rest_rotation=np.eye(3),
    )
