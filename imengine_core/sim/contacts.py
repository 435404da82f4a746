"""Collision queries on a compiled scene: penetration depth and who touches whom."""

from __future__ import annotations

import mujoco

from .scene import SimScene


def _geom_owner(scene: SimScene) -> list[str]:
    names = {v: k for k, v in scene.object_ids.items()}
    return [names.get(int(i), "") for i in scene.geom_object_id]


def max_penetration(scene: SimScene, name: str) -> float:
    """Deepest penetration [m] (>= 0) between object ``name`` and anything else, at the current state."""
    mujoco.mj_forward(scene.model, scene.data)
    owner = _geom_owner(scene)
    depth = 0.0
    for c in scene.data.contact[: scene.data.ncon]:
        a, b = owner[c.geom1], owner[c.geom2]
        if (a == name) != (b == name):
            depth = max(depth, -float(c.dist))
    return depth


def touching(scene: SimScene, name: str, tol: float = 1e-3) -> frozenset[str]:
    """Names of the objects (``table``, ``wall``, ``anchor``…) within ``tol`` [m] of ``name``."""
    mujoco.mj_forward(scene.model, scene.data)
    owner = _geom_owner(scene)
    out = set()
    for c in scene.data.contact[: scene.data.ncon]:
        a, b = owner[c.geom1], owner[c.geom2]
        if c.dist <= tol and (a == name) != (b == name):
            out.add(b if a == name else a)
    return frozenset(out)
