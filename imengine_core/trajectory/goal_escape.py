"""Escape paths for stage (d): reversed into the insertion path the arm follows.

``escape_and_insert`` keeps the first escape path that the warm-started forward insertion MPC
carries into the goal; ``held_gripper_path`` plans the escape of the object together with the
gripper that holds it.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..sim.scene import SceneLayout, compile_scene
from .escape import plan_escape, scene_with_held_gripper
from .goal_settings import GoalTrajectorySettings
from .grasp_pose import GripperProxy
from .insertion import insert

_DEFAULT_SETTINGS = GoalTrajectorySettings()  # frozen: one instance serves every call


def escape_and_insert(
    layout: SceneLayout, T_goal: np.ndarray, settings: GoalTrajectorySettings = _DEFAULT_SETTINGS,
    accept=None, target: str = "target", anchor: str = "anchor",
):
    """Escape paths at the clearances ``settings.escape_clearances`` (for each of ``settings.escape_seeds``) in
    turn, each checked by the warm-started forward insertion MPC; the first that the MPC carries into the goal
    is kept (else the first collision-free one: both searches are sampling-based, so restarts help).

    A path that keeps a few mm from the anchor is what lets a mug's handle thread onto its branch in
    simulation, where the grazing path jams; a bottle sliding into a tight cell needs the grazing one, so
    both are tried.

    Returns:
        ``(EscapePath, InsertionResult, tries)``, ``tries`` listing ``{clearance_mm, escape_ok, insertion_ok,
        reason}`` per clearance tried.
    """
    tries = []
    first: Any = None  # (EscapePath, InsertionResult | None) of the first collision-free path, else the first
    scene = compile_scene(layout)
    undirected = [(seed, c, None) for seed in settings.escape_seeds for c in settings.escape_clearances]
    directed = [(settings.escape_seeds[0], c, tuple(u)) for u in settings.escape_directions
                for c in settings.escape_clearances]
    for k, (seed, c, u) in enumerate(undirected + directed):
        if k == len(undirected) and first is not None and first[1] is not None:
            break  # an undirected path cleared the anchor: the directed ones are only for when none did
        extra: dict[str, Any] = {} if u is None else {"direction": u, "w_direction": settings.escape_direction_weight}
        esc = plan_escape(scene, target, T_goal, anchor, replace(settings.escape, path_clearance=c, seed=seed, **extra))
        try_ = {"clearance_mm": c * 1e3, "seed": seed, "direction": u, "escape_ok": bool(esc.ok)}
        if not esc.ok:
            tries.append({**try_, "insertion_ok": False,
                          "reason": f"escape clearance {esc.clearance * 1e3:.1f} mm after {esc.steps} steps"})
            first = first or (esc, None)
            continue
        ins = insert(layout, T_goal, esc.insertion(), target, settings.insertion, accept=accept)
        tries.append({**try_, "insertion_ok": bool(ins.ok), "reason": ins.reason})
        if ins.ok:
            return esc, ins, tries
        if first is None or first[1] is None:
            first = (esc, ins)
    return first[0], first[1], tries


def held_gripper_path(
    layout: SceneLayout, T_goal: np.ndarray, T_og: np.ndarray, opening: float,
    settings: GoalTrajectorySettings = _DEFAULT_SETTINGS, target: str = "target", anchor: str = "anchor",
    proxy: GripperProxy | None = None,
) -> np.ndarray | None:
    """``(K, 4, 4)`` insertion path (free space -> ``T_goal``) of the object together with the gripper that
    holds it at ``T_og`` (jaws ``opening`` [m] apart, as in the IK's collision model), or ``None`` when no
    escape at the settings' clearances and seeds clears the anchor.

    The gripper is the grasp sampler's proxy (pads, finger links, palm and wrist column), fixed to the
    object (``scene_with_held_gripper``), so the path keeps the gripper, not only the object, off the
    anchor, table and wall.
    """
    proxy = proxy or GripperProxy()
    wrist = (proxy.wrist_radius, proxy.wrist_length / 2,
             proxy.palm_z - proxy.palm_half[2] - proxy.wrist_length / 2)
    scene = scene_with_held_gripper(layout, T_og, proxy.boxes(opening), target, wrist)
    # Drawn away from the anchor (its bounding-box centre towards the goal's TCP), then undirected.
    anc = {o.name: o for o in layout.objects}[anchor]
    centre = anc.T_wo[:3, :3] @ anc.asset.bounds.mean(axis=0) + anc.T_wo[:3, 3]
    away = (T_goal @ T_og)[:3, 3] - centre
    directed: dict[str, Any] = {"direction": tuple(away / max(np.linalg.norm(away), 1e-9)),
                "w_direction": settings.held_direction_weight}
    for extra in (directed, {}):
        for seed in settings.escape_seeds:
            for c in settings.escape_clearances:
                esc = plan_escape(scene, target, T_goal, anchor,
                                  replace(settings.escape, path_clearance=c, seed=seed, **extra))
                if esc.ok:
                    return esc.insertion()
    return None
