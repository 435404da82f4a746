"""The goal turned about the target's rotational symmetry axis, so that the side up at the start is up at it."""

from __future__ import annotations

import numpy as np

from ..assets.asset import Asset
from ..geometry.se3 import make_T, rot_axis_angle
from ..sim.scene import SceneLayout, compile_scene
from ..sim.settle import settle


def symmetric_goal_roll(target: Asset, T_start: np.ndarray, T_goal: np.ndarray, min_perp: float = 0.3) -> float | None:
    """Turn [rad] about the target's symmetry axis that, applied to ``T_goal`` (``T_goal @ R_axis(turn)``), puts
    the side of the target that faces up at ``T_start`` up at the goal too; ``None`` without a symmetry axis
    (annotations ``axes['symmetry_axis']``, through the object origin) or when the axis is near vertical at
    either pose (``min_perp``: smallest horizontal part of the up direction, object frame).

    A rotationally symmetric target occupies the same space at every such turn of its goal, and the goal
    relation does not depend on it; only a label shows the turn in the image (the bottle's six stripes,
    modulo 60 deg), and the validated goal's roll comes from the hypothesis it started from (the
    benchmark's bottles lie at a random roll). A parallel-jaw grasp on a lying bottle or tube can only come
    from above, so with the goal rolled by 180 deg the jaws would reach it from below, through the rack's
    rails; with the up sides matched the same grasp comes from above at the goal. With a discrete
    symmetry (``scalars['symmetry_order']`` n > 0) the turn is rounded to a multiple of 2 pi / n.
    """
    ann = target.annotations
    if "symmetry_axis" not in ann.axes:
        return None
    a = np.asarray(ann.axes["symmetry_axis"], float)
    a = a / np.linalg.norm(a)
    up = np.array([0.0, 0.0, 1.0])
    u_s, u_g = T_start[:3, :3].T @ up, T_goal[:3, :3].T @ up
    u_s, u_g = u_s - (u_s @ a) * a, u_g - (u_g @ a) * a
    if min(np.linalg.norm(u_s), np.linalg.norm(u_g)) < min_perp:
        return None
    # R_axis(turn) maps u_s onto u_g, so that (T_goal @ R_axis(turn))^T up = u_s.
    turn = float(np.arctan2(np.cross(u_s, u_g) @ a, u_s @ u_g))
    order = int(ann.scalars.get("symmetry_order", 0))
    if order > 0:
        step = 2 * np.pi / order
        turn = float(np.round(turn / step) * step)
    return turn


def rolled_goal(
    layout: SceneLayout, T_goal: np.ndarray, path: np.ndarray, turn: float, target: str = "target",
    seconds: float = 2.0, pos_tol: float = 0.01, rot_tol_deg: float = 5.0, max_penetration: float = 0.001,
) -> tuple[np.ndarray, np.ndarray, str]:
    """The goal and insertion path turned by ``turn`` [rad] about the target's symmetry axis, with the turned
    goal checked in physics (``settle``: it must start at most ``max_penetration`` [m] inside anything and
    drift under ``pos_tol`` [m] / ``rot_tol_deg`` [deg] in ``seconds`` [s]; its collision hulls need not be
    exactly symmetric).

    Returns:
        ``(T_goal_turned (4, 4), path_turned (K, 4, 4), reason)``; the goal is the settled pose and ends the
        path; ``reason`` is empty when the check passed.
    """
    objs = {o.name: o for o in layout.objects}
    a = np.asarray(objs[target].asset.annotations.axes["symmetry_axis"], float)
    T_r = make_T(rot_axis_angle(a, turn))
    res = settle(compile_scene(layout), target, T_goal @ T_r, seconds)
    path_r = np.stack([T @ T_r for T in np.asarray(path, float)])
    path_r[-1] = res.T_end
    why = ""
    if res.initial_penetration > max_penetration:
        why = f"turned goal starts {res.initial_penetration * 1e3:.1f} mm in collision"
    elif res.translation_drift > pos_tol or res.rotation_drift > rot_tol_deg:
        why = f"turned goal drifts {res.translation_drift * 1e3:.1f} mm / {res.rotation_drift:.1f} deg"
    return res.T_end, path_r, why
