"""Relation ``mug_on_tree``: the mug hangs by its handle on one branch of the mug tree.

The goal pose is a static equilibrium computed from the annotations: the branch
passes through the handle loop, the inner top of the handle rests on the top
line of the branch, and the mug's centre of mass hangs straight below that
contact. The branch is inclined, so the contact normal leans by the branch angle
and friction (coefficient 1 in the scene) carries the along-branch load.
"""

from __future__ import annotations

import numpy as np

from ...geometry.se3 import make_T, rot_z
from ..asset import Asset
from ..relations import GoalRelation, register_relation


def _frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frame ``(3, 3)`` whose first column is ``a`` and second lies in span(a, b)."""
    e1 = a / np.linalg.norm(a)
    e2 = b - (b @ e1) * e1
    e2 /= np.linalg.norm(e2)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=1)


def hanging_rotation(mug: Asset, alpha: float, side: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mug orientation hanging from a rod inclined by ``alpha`` [rad].

    Returns ``R`` (object to "branch frame" B: z up, x the horizontal direction of
    the branch), the contact point on the handle surface ``(3,)`` in the object
    frame, and the contact normal in the object frame (pointing from the branch
    into the handle).
    """
    A = mug.annotations
    c, com = A.points["handle_arc_center"], A.points["com"]
    rho, r_h = A.scalars["handle_arc_radius"], A.scalars["handle_rod_radius"]
    y = A.axes["handle_axis"]
    u = (c - com) / np.linalg.norm(c - com)
    q = c + rho * u  # point of the handle centreline straight above the loop centre when hanging
    beta = alpha
    for _ in range(20):  # fixed point: angle(contact - com, normal) == alpha
        n = np.cos(beta) * u + side * np.sin(beta) * y
        p_c = q - r_h * n
        a = (p_c - com) / np.linalg.norm(p_c - com)
        beta += alpha - np.arccos(np.clip(a @ n, -1, 1))
    # In B the branch normal at its top line is cos(alpha) z - sin(alpha) x.
    n_b = np.array([-np.sin(alpha), 0.0, np.cos(alpha)])
    R = _frame(np.array([0.0, 0.0, 1.0]), n_b) @ _frame(a, n).T
    return R, p_c, n


def place_mug_tree(anchor: Asset) -> np.ndarray:
    """The tree stands at the origin, turned so that no branch points at the camera (+x)."""
    n = int(anchor.annotations.scalars["n_branches"])
    return make_T(rot_z(np.pi / n / 2 + np.pi / 8), np.zeros(3))


def sample_mug_goal(target: Asset, anchor: Asset, T_wa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A mug pose hanging on a random branch, at a random place along it."""
    A = anchor.annotations
    n = int(A.scalars["n_branches"])
    k = int(rng.integers(n))
    root, d = A.points[f"branch{k}_root"], A.axes[f"branch{k}_dir"]
    L, r_b = A.scalars["branch_length"], A.scalars["branch_radius"]
    alpha = float(np.arcsin(np.clip(d[2], -1, 1)))
    R_B, p_c, _ = hanging_rotation(target, alpha, side=float(rng.choice([-1.0, 1.0])))
    # Branch frame B in the anchor frame: x along the horizontal part of d, z up.
    h = np.array([d[0], d[1], 0.0]) / np.linalg.norm(d[:2])
    R_aB = np.stack([h, np.cross([0.0, 0.0, 1.0], h), [0.0, 0.0, 1.0]], axis=1)
    # Keep the cup clear of the post and of the rounded tip.
    mug_r = target.annotations.scalars["radius"]
    s_min = (A.scalars["post_radius"] + mug_r + 0.012) / np.cos(alpha)
    s_max = L - r_b - 0.015
    s = rng.uniform(s_min, max(s_min, s_max))
    n_b = R_aB @ np.array([-np.sin(alpha), 0.0, np.cos(alpha)])
    p_a = root + s * d + (r_b + 2e-4) * n_b  # contact point on the branch, anchor frame
    R_ao = R_aB @ R_B
    T_ao = make_T(R_ao, p_a - R_ao @ p_c)
    return T_wa @ T_ao


MUG_ON_TREE = register_relation(
    GoalRelation(
        name="mug_on_tree",
        target_kinds=("mug",),
        anchor_kinds=("mug_tree",),
        needs_wall=False,
        place_anchor=place_mug_tree,
        sample_goal=sample_mug_goal,
    )
)
