"""Goal relation ``scissors_on_bar``: the scissors hang from the holder bar by one finger loop.

The hanging pose is the static equilibrium of the polygonal loop on the round
bar: the bar sits in the corner of the loop's hole at the vertex ``k`` that
ends up on top, and the centre of mass hangs straight below the bar axis.
"""

from __future__ import annotations

import numpy as np

from ...errors import AssetError
from ...geometry.se3 import make_T, transform_points
from ..asset import Asset
from ..relations import GoalRelation, register_relation

DROP_GAP = 5e-4  # [m] start the loop this far above its resting contact
END_MARGIN = 3e-3  # [m] free space between the loop and the post / the knob


def place_holder(anchor: Asset) -> np.ndarray:
    """``T_wa``: stand on the table at the origin, bar pointing at the +x camera."""
    return np.eye(4)


def hang_pose(target: Asset, loop: str, bar_point_w: np.ndarray, bar_axis_w: np.ndarray, sign: float,
              gap: float, r_bar: float) -> np.ndarray:
    """``T_wo`` of scissors hanging at rest by ``loop`` from a horizontal bar.

    Args:
        target: scissors asset (annotations ``loop_*``, ``com``).
        loop: ``"a"`` or ``"b"``.
        bar_point_w: ``(3,)`` point on the bar axis [m] where the loop hangs.
        bar_axis_w: ``(3,)`` horizontal unit bar axis in the world.
        sign: +1 or -1: which way the loop normal points along the bar.
        gap: [m] lift above the resting contact.
        r_bar: bar radius [m].
    """
    ta = target.annotations
    c = ta.points[f"loop_{loop}_center"]
    n = int(ta.scalars["loop_sides"])
    r_in, phase = ta.scalars["loop_inner_radius"], ta.scalars["loop_phase"]
    ang = phase + 2 * np.pi * np.arange(n) / n
    u = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)
    # Bar axis when the bar is wedged in the polygon corner at vertex k (corner half-angle pi/2 - pi/n).
    b = c + (r_in - r_bar / np.cos(np.pi / n)) * u
    com = ta.points["com"].copy()
    com[2] = c[2]
    up = b - com
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    k = int(np.argmax(np.sum(up * u, axis=1)))
    a_o, n_o = up[k], ta.axes["loop_normal"]
    B = sign * np.asarray(bar_axis_w, float)
    z_w = np.array([0.0, 0.0, 1.0])
    R_obj = np.stack([a_o, np.cross(n_o, a_o), n_o], axis=1)
    R_wld = np.stack([z_w, np.cross(B, z_w), B], axis=1)
    R = R_wld @ R_obj.T
    t = np.asarray(bar_point_w, float) + gap * z_w - R @ b[k]
    return make_T(R, t)


def sample_scissors_on_bar(target: Asset, anchor: Asset, T_wa: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Scissors hanging by a random loop, facing either way, somewhere along the free bar."""
    ta, aa = target.annotations, anchor.annotations
    r_bar = aa.scalars["bar_radius"]
    if ta.scalars["loop_inner_radius"] * np.cos(np.pi / ta.scalars["loop_sides"]) <= r_bar + 1e-3:
        raise AssetError("scissors_on_bar: the finger loop is too small for the bar")
    p0, p1 = transform_points(T_wa, aa.points["bar_start"]), transform_points(T_wa, aa.points["bar_end"])
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    half = ta.scalars["loop_thickness"] / 2 + END_MARGIN
    L = float(np.linalg.norm(p1 - p0))
    if L < 2 * half:
        raise AssetError("scissors_on_bar: bar too short for the scissors' loop")
    s = rng.uniform(half, L - half)
    T = hang_pose(target, str(rng.choice(["a", "b"])), p0 + s * axis, axis, float(rng.choice([-1.0, 1.0])),
                  DROP_GAP, r_bar)
    low = min(transform_points(T, h.vertices)[:, 2].min() for h in target.collision)
    if low < T_wa[2, 3] + aa.scalars["base_top"] + 2e-3:
        raise AssetError("scissors_on_bar: hanging scissors would reach the base; raise bar_height")
    return T


SCISSORS_ON_BAR = register_relation(
    GoalRelation(
        name="scissors_on_bar",
        target_kinds=("scissors",),
        anchor_kinds=("holder_bar",),
        needs_wall=False,
        place_anchor=place_holder,
        sample_goal=sample_scissors_on_bar,
    )
)
