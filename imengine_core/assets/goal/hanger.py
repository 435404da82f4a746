"""Clothes hanger: a wire triangle with a hook on top (target of ``hanger_on_hooks``).

Object frame: the hanger lies in the xz plane as it hangs (z up), the bottom bar
runs along x at z = 0 and the neck is at x = 0; the hook curls over towards +x.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ...geometry.se3 import rot_x
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..primitives import arc_points, concatenate, polyline_capsules
from ..registry import AssetParams, register
from ..rest import pieces_com


class HangerParams(AssetParams):
    width: float = Field(0.40, ge=0.34, le=0.44, description="bottom bar length [m]")
    shoulder_height: float = Field(0.16, ge=0.12, le=0.20, description="bottom bar to neck [m]")
    stem: float = Field(0.02, ge=0.012, le=0.03, description="neck to hook start [m]")
    hook_radius: float = Field(0.022, ge=0.018, le=0.026, description="hook bend radius (centreline) [m]")
    wire_radius: float = Field(0.003, ge=0.0025, le=0.004, description="wire radius [m]")
    mass: float = Field(0.08, ge=0.05, le=0.12, description="mass [kg]")
    r: float = Field(0.75, ge=0.0, le=1.0, description="colour red [0-1]")
    g: float = Field(0.76, ge=0.0, le=1.0, description="colour green [0-1]")
    b: float = Field(0.78, ge=0.0, le=1.0, description="colour blue [0-1]")


@register("clothes_hanger", HangerParams, role="goal_target")
def make_hanger(p: HangerParams) -> AssetDesign:
    """A plain metal wire hanger."""
    W, Ht, r = p.width, p.shoulder_height, p.wire_radius
    neck = np.array([0.0, 0.0, Ht])
    body = np.array([neck, [W / 2, 0, 0], [-W / 2, 0, 0], neck + [0.0, 0.0, 1e-4]])
    top = neck + [0.0, 0.0, p.stem]
    c = top + [p.hook_radius, 0.0, 0.0]
    hook = np.vstack([neck, arc_points(c, p.hook_radius, np.pi, -np.pi / 4, 12)])
    pieces = polyline_capsules(body, r) + polyline_capsules(hook, r)
    com = pieces_com(pieces)
    ann = Annotations(
        points={"hook_center": c, "hook_top": c + [0.0, 0.0, p.hook_radius], "hook_tip": hook[-1], "neck": neck,
                "com": com},
        axes={"hook_axis": np.array([0.0, 1.0, 0.0])},
        scalars={"hook_radius": p.hook_radius, "wire_radius": r, "width": W},
    )
    return AssetDesign(
        visual=[VisualPart(concatenate(pieces), rgba=(p.r, p.g, p.b, 1.0))],
        collision=[CollisionPart(m, convex=True) for m in pieces],
        mass=p.mass,
        annotations=ann,
        rest_rotation=rot_x(np.pi / 2),  # lying flat: the hanger's plane on the table
    )
