"""Test tube (goal target of ``tube_in_rack``): a round-bottom glass tube with a rim.

Object frame: the tube axis is +z, the lowest point of the round bottom is the
origin, the open end is at ``z = length``.

The module also holds two helpers shared by the round goal targets of this
package (tube, bottle): the centre of mass of convex collision pieces as MuJoCo
computes it, and a rest rotation picked from the stable poses of their hull.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ...errors import AssetError
from .. import primitives as P
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..registry import AssetParams, register
from ..rest import pieces_com, stable_rest_rotation

SECTIONS = 24  # facets of the tube's collision polygon


class TestTubeParams(AssetParams):
    """Round-bottom test tube; lengths in [m], mass in [kg]."""

    radius: float = Field(0.0078, ge=0.0072, le=0.0085, description="outer radius of the tube [m]")
    length: float = Field(0.125, ge=0.10, le=0.15, description="bottom to rim [m]")
    wall: float = Field(0.0009, ge=0.0007, le=0.0012, description="glass wall thickness [m]")
    rim_lip: float = Field(0.0009, ge=0.0006, le=0.0012, description="how far the rim flares out [m]")
    rim_height: float = Field(0.003, ge=0.002, le=0.004, description="height of the rim [m]")
    mass: float = Field(0.012, ge=0.008, le=0.02, description="glass mass [kg]")


def _outer_profile(r: float, length: float, n_arc: int = 8) -> np.ndarray:
    """``(r, z)`` profile of the solid tube: hemispherical bottom, straight wall to ``length``."""
    a = np.linspace(-np.pi / 2, 0.0, n_arc + 1)
    arc = np.stack([r * np.cos(a), r + r * np.sin(a)], axis=1)
    arc[0] = [0.0, 0.0]
    return np.vstack([arc, [[r, length], [0.0, length]]])


@register("test_tube", TestTubeParams, role="goal_target")
def test_tube(p: TestTubeParams) -> AssetDesign:
    """Glass test tube with a round bottom and a flared rim."""
    r, L = p.radius, p.length
    if p.wall >= r / 2:
        raise AssetError("test_tube: wall must be thinner than half the radius")
    r_rim = r + p.rim_lip
    # Visual: a hollow glass shell (outer wall, rim, inner wall) in one lathe profile.
    outer = _outer_profile(r, L - p.rim_height)[:-1]
    ri = r - p.wall
    a = np.linspace(0.0, -np.pi / 2, 9)
    inner = np.stack([ri * np.cos(a), r + ri * np.sin(a)], axis=1)
    inner[-1, 0] = 0.0
    shell = np.vstack([outer, [[r_rim, L - p.rim_height], [r_rim, L], [ri, L]], inner])
    glass = P.revolve(shell, sections=48)
    visual = [VisualPart(glass, rgba=(0.80, 0.90, 0.95, 0.45))]

    body = P.revolve(_outer_profile(r, L), sections=SECTIONS).convex_hull
    rim = P.cylinder(r_rim, p.rim_height, center=(0.0, 0.0, L - p.rim_height / 2), sections=SECTIONS)
    pieces = [body, rim]
    com = pieces_com(pieces)
    ann = Annotations(
        points={"bottom": np.zeros(3), "top": np.array([0.0, 0.0, L]), "com": com},
        # Untextured glass of revolution: the rotation about the axis is not visible.
        axes={"tube_axis": np.array([0.0, 0.0, 1.0]), "symmetry_axis": np.array([0.0, 0.0, 1.0])},
        scalars={"radius": r, "rim_radius": r_rim, "length": L, "symmetry_order": 0.0},
    )
    R_rest = stable_rest_rotation(pieces, ann.axes["tube_axis"], horizontal=True)
    return AssetDesign(
        visual=visual,
        collision=[CollisionPart(m, convex=True) for m in pieces],
        mass=p.mass,
        annotations=ann,
        rest_rotation=R_rest,
    )
