"""Wall hooks: a rail plate mounted on the wall carrying J-shaped hooks (anchor of ``hanger_on_hooks``).

Object frame: the plate's back face is the plane x = 0 (it goes on the wall), the
hooks stick out along +x, z is up and the origin is the centre of the back face;
hook arms are horizontal at z = 0 and end in an upturned tip.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..asset import Annotations, AssetDesign, CollisionPart, VisualPart
from ..primitives import box, capsule_between, concatenate, noise_texture, with_box_uv
from ..registry import AssetParams, register


class WallHooksParams(AssetParams):
    n_hooks: int = Field(3, ge=2, le=4, description="number of hooks")
    spacing: float = Field(0.09, ge=0.07, le=0.11, description="hook spacing along the plate [m]")
    plate_height: float = Field(0.06, ge=0.05, le=0.08, description="plate height [m]")
    plate_thickness: float = Field(0.015, ge=0.012, le=0.02, description="plate thickness [m]")
    arm_length: float = Field(0.07, ge=0.06, le=0.08, description="hook arm length from the plate [m]")
    arm_radius: float = Field(0.005, ge=0.004, le=0.006, description="hook rod radius [m]")
    tip_rise: float = Field(0.025, ge=0.018, le=0.03, description="height of the upturned tip [m]")
    mass: float = Field(0.6, ge=0.3, le=1.0, description="mass [kg]")
    grain_seed: int = Field(5, ge=0, le=99, description="seed of the plate's wood texture")


@register("wall_hooks", WallHooksParams, role="goal_anchor")
def make_wall_hooks(p: WallHooksParams) -> AssetDesign:
    """A wooden rail with metal J-hooks."""
    t = p.plate_thickness
    ys = (np.arange(p.n_hooks) - (p.n_hooks - 1) / 2) * p.spacing
    plate = box((t, (p.n_hooks - 1) * p.spacing + 0.06, p.plate_height), center=(t / 2, 0, 0))
    hooks = []
    ann = Annotations(
        axes={"arm_axis": np.array([1.0, 0.0, 0.0]), "wall_normal": np.array([1.0, 0.0, 0.0])},
        scalars={"n_hooks": float(p.n_hooks), "arm_radius": p.arm_radius, "plate_front": t,
                 "arm_length": p.arm_length},
    )
    for k, y in enumerate(ys):
        root = np.array([t - 0.004, y, 0.0])
        end = np.array([t + p.arm_length, y, 0.0])
        tip = end + np.array([0.006, 0.0, p.tip_rise])
        hooks += [capsule_between(root, end, p.arm_radius), capsule_between(end, tip, p.arm_radius)]
        ann.points[f"hook{k}_root"] = np.array([t, y, 0.0])
        ann.points[f"hook{k}_end"] = end
        ann.points[f"hook{k}_tip"] = tip
    wood = noise_texture((0.50, 0.33, 0.20), amplitude=0.2, seed=p.grain_seed)
    visual = [VisualPart(with_box_uv(plate, scale=6.0), texture=wood),
              VisualPart(concatenate(hooks), rgba=(0.25, 0.25, 0.27, 1.0))]
    return AssetDesign(
        visual=visual,
        collision=[CollisionPart(m, convex=True) for m in [plate, *hooks]],
        mass=p.mass,
        annotations=ann,
        rest_rotation=np.eye(3),
    )
