"""Relation ``hanger_on_hooks``: the hanger hangs by its hook on one arm of the wall hooks.

Equilibrium from the annotations: the hook arm (horizontal, normal to the wall)
threads the hanger's hook bend; the inner top of the bend rests on the arm and
the hanger's centre of mass hangs straight below that contact, with the hanger's
plane parallel to the wall.
"""

from __future__ import annotations

import numpy as np

from ...geometry.se3 import make_T
from ..asset import Asset
from ..fixtures import Wall
from ..relations import GoalRelation, register_relation

MOUNT_HEIGHT = 0.55  # hook arms above the table top [m]


def place_wall_hooks(anchor: Asset) -> np.ndarray:
    """Back face on the wall's front face (x = ``Wall().x``), facing the camera at +x."""
    return make_T(np.eye(3), np.array([Wall().x, 0.0, MOUNT_HEIGHT]))


def sample_hanger_goal(target: Asset, anchor: Asset, T_wa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The hanger hanging on a random hook, at a random distance along the arm."""
    H, A = target.annotations, anchor.annotations
    k = int(rng.integers(int(A.scalars["n_hooks"])))
    c, com = H.points["hook_center"], H.points["com"]
    rho, r_w = H.scalars["hook_radius"], H.scalars["wire_radius"]
    r_a = A.scalars["arm_radius"]
    u = (c - com) / np.linalg.norm(c - com)  # points up when hanging (in the hanger's plane)
    # Contact on the bend's inner side where the bend is straight above the centre of mass.
    p_contact = c + (rho - r_w) * u
    y = H.axes["hook_axis"]
    side = float(rng.choice([-1.0, 1.0]))  # hook opening to the left or right
    # Rotation: u -> world up, hook axis -> +/- arm axis (x).
    E = np.stack([u, y, np.cross(u, y)], axis=1)
    F = np.stack([np.array([0.0, 0.0, 1.0]), side * A.axes["arm_axis"],
                  np.cross([0.0, 0.0, 1.0], side * A.axes["arm_axis"])], axis=1)
    R_ao = F @ E.T
    root, end = A.points[f"hook{k}_root"], A.points[f"hook{k}_end"]
    margin = r_w + 0.012
    s = rng.uniform(margin, np.linalg.norm(end - root) - margin)
    arm_top = root + s * A.axes["arm_axis"] + np.array([0.0, 0.0, r_a + 2e-4])
    T_ao = make_T(R_ao, arm_top - R_ao @ p_contact)
    return T_wa @ T_ao


HANGER_ON_HOOKS = register_relation(
    GoalRelation(
        name="hanger_on_hooks",
        target_kinds=("clothes_hanger",),
        anchor_kinds=("wall_hooks",),
        needs_wall=True,
        place_anchor=place_wall_hooks,
        sample_goal=sample_hanger_goal,
    )
)
