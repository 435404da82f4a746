"""Mug tree: a vertical post on a heavy round base with upward-angled branches.

Object frame: z up along the post, the bottom centre of the base is the origin.
Branch ``k`` leaves the post at azimuth ``2 pi k / n`` (from +x) and rises at
``branch_angle`` above the horizontal; its end is a rounded tip.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..primitives import capsule_between, cylinder, noise_texture, with_cylindrical_uv
from ..registry import AssetParams, register


class MugTreeParams(AssetParams):
    base_radius: float = Field(0.085, ge=0.075, le=0.10, description="base disc radius [m]")
    base_thickness: float = Field(0.022, ge=0.018, le=0.03, description="base disc thickness [m]")
    post_radius: float = Field(0.013, ge=0.010, le=0.015, description="post radius [m]")
    post_height: float = Field(0.34, ge=0.30, le=0.38, description="post height above the base [m]")
    n_branches: int = Field(4, ge=3, le=4, description="number of branches")
    branch_height: float = Field(0.85, ge=0.75, le=0.90, description="branch root height, fraction of the post")
    branch_length: float = Field(0.14, ge=0.12, le=0.16, description="branch length [m]")
    branch_angle_deg: float = Field(25.0, ge=15.0, le=30.0, description="branch rise above horizontal [deg]")
    branch_radius: float = Field(0.005, ge=0.004, le=0.006, description="branch radius [m]")
    mass: float = Field(1.2, ge=0.8, le=1.6, description="mass [kg]")
    grain_seed: int = Field(3, ge=0, le=99, description="seed of the wood texture")


def branch_frames(p: MugTreeParams) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per branch: root on the post axis ``(3,)`` [m] and unit direction ``(3,)``."""
    z0 = p.base_thickness + p.branch_height * p.post_height
    a = np.radians(p.branch_angle_deg)
    out = []
    for k in range(p.n_branches):
        phi = 2 * np.pi * k / p.n_branches
        d = np.array([np.cos(a) * np.cos(phi), np.cos(a) * np.sin(phi), np.sin(a)])
        out.append((np.array([0.0, 0.0, z0]), d))
    return out


@register("mug_tree", MugTreeParams, role="goal_anchor")
def make_mug_tree(p: MugTreeParams) -> AssetDesign:
    """A wooden mug tree with upward-angled branches."""
    bt, ph = p.base_thickness, p.post_height
    base = cylinder(p.base_radius, bt, center=(0, 0, bt / 2), sections=48)
    post = cylinder(p.post_radius, ph, center=(0, 0, bt + ph / 2), sections=32)
    cap = capsule_between((0, 0, bt + ph - p.post_radius), (0, 0, bt + ph), p.post_radius * 1.1)
    branches = []
    ann = Annotations(
        axes={"post_axis": np.array([0.0, 0.0, 1.0])},
        scalars={
            "n_branches": float(p.n_branches),
            "branch_radius": p.branch_radius,
            "branch_length": p.branch_length,
            "post_radius": p.post_radius,
            "branch_angle": np.radians(p.branch_angle_deg),
        },
    )
    for k, (root, d) in enumerate(branch_frames(p)):
        tip = root + p.branch_length * d
        branches.append(capsule_between(root, tip, p.branch_radius, count=(12, 12)))
        ann.points[f"branch{k}_root"] = root
        ann.points[f"branch{k}_tip"] = tip
        ann.axes[f"branch{k}_dir"] = d
    wood = noise_texture((0.55, 0.38, 0.22), amplitude=0.2, seed=p.grain_seed)
    visual = [
        VisualPart(with_cylindrical_uv(base), texture=wood),
        VisualPart(with_cylindrical_uv(post), texture=wood),
        VisualPart(cap, rgba=(0.45, 0.30, 0.18, 1.0)),
        *[VisualPart(b, rgba=(0.45, 0.30, 0.18, 1.0)) for b in branches],
    ]
    pieces = [base, post, cap, *branches]
    return AssetDesign(
        visual=visual,
        collision=[CollisionPart(m, convex=True) for m in pieces],
        mass=p.mass,
        annotations=ann,
        rest_rotation=np.eye(3),
    )
