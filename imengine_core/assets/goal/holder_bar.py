"""Scissors holder (goal anchor of ``scissors_on_bar``): a stand with a horizontal bar.

Anchor frame: z up, the base plate lies on z = 0. A square post rises at the
back (negative x); the round bar sticks out of it along +x, towards the
camera, and ends in a stop knob, so scissors hung by a loop face the camera.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from .. import primitives as P
from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..registry import AssetParams, register

BAR_SECTIONS = 48


class HolderBarParams(AssetParams):
    """Stand with a cantilevered bar; lengths in [m], mass in [kg]."""

    bar_height: float = Field(0.27, ge=0.25, le=0.30, description="height of the bar axis above the table [m]")
    bar_length: float = Field(0.10, ge=0.08, le=0.12, description="free bar length from the post to the knob [m]")
    bar_radius: float = Field(0.005, ge=0.004, le=0.006, description="[m]")
    post_width: float = Field(0.025, ge=0.02, le=0.03, description="square post side [m]")
    base_length: float = Field(0.18, ge=0.16, le=0.20, description="base plate size along x [m]")
    base_width: float = Field(0.14, ge=0.12, le=0.16, description="base plate size along y [m]")
    base_thickness: float = Field(0.015, ge=0.012, le=0.018, description="[m]")
    mass: float = Field(1.2, ge=0.8, le=2.0, description="[kg]")


@register("holder_bar", HolderBarParams, role="goal_anchor")
def holder_bar(p: HolderBarParams) -> AssetDesign:
    """Base plate, square post, round cantilever bar with an end knob."""
    pw, zb = p.post_width, p.bar_height
    x_post = -p.base_length / 2 + pw / 2 + 0.01
    x0 = x_post + pw / 2  # bar leaves the post face here
    x1 = x0 + p.bar_length  # and reaches the knob here
    knob_r, knob_l = p.bar_radius + 0.004, 0.008

    base = P.box((p.base_length, p.base_width, p.base_thickness), center=(0.0, 0.0, p.base_thickness / 2))
    post_h = zb + 0.03 - p.base_thickness
    post = P.box((pw, pw, post_h), center=(x_post, 0.0, p.base_thickness + post_h / 2))
    bar = P.cylinder_between([x0 - 0.002, 0.0, zb], [x1, 0.0, zb], p.bar_radius, sections=BAR_SECTIONS)
    knob = P.cylinder_between([x1, 0.0, zb], [x1 + knob_l, 0.0, zb], knob_r, sections=BAR_SECTIONS)

    wood = P.noise_texture((0.45, 0.30, 0.18), amplitude=0.2, seed=11)
    visual = [
        VisualPart(P.with_box_uv(base, scale=6.0), rgba=(0.45, 0.30, 0.18, 1.0), texture=wood),
        VisualPart(P.concatenate([post, bar, knob]), rgba=(0.12, 0.12, 0.13, 1.0)),
    ]
    ann = Annotations(
        points={"bar_start": np.array([x0, 0.0, zb]), "bar_end": np.array([x1, 0.0, zb])},
        axes={"bar_axis": np.array([1.0, 0.0, 0.0])},
        scalars={"bar_radius": p.bar_radius, "base_top": p.base_thickness, "knob_radius": knob_r},
    )
    return AssetDesign(
        visual=visual, collision=[CollisionPart(m, convex=True) for m in (base, post, bar, knob)],
        mass=p.mass, annotations=ann,
    )
