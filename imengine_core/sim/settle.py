"""Let a target settle under gravity and contact; measure how far it drifted."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..geometry.se3 import pose_error
from .contacts import max_penetration, touching
from .scene import SimScene


@dataclass(frozen=True)
class SettleResult:
    """Outcome of a settle rollout.

    Attributes:
        T_start: ``(4, 4)`` pose the target started from.
        T_end: ``(4, 4)`` pose after the rollout.
        translation_drift: [m].
        rotation_drift: [deg].
        initial_penetration: deepest penetration at the start [m].
        touching: what the target touches at the end.
    """

    T_start: np.ndarray
    T_end: np.ndarray
    translation_drift: float
    rotation_drift: float
    initial_penetration: float
    touching: frozenset[str]


def settle(scene: SimScene, name: str, T_wo: np.ndarray, seconds: float = 2.0) -> SettleResult:
    """Places free object ``name`` at ``T_wo`` at rest, steps ``seconds`` [s], and reports drift."""
    mujoco.mj_resetData(scene.model, scene.data)
    scene.set_object_pose(name, T_wo)
    pen = max_penetration(scene, name)
    n = int(round(seconds / scene.model.opt.timestep))
    for _ in range(n):
        mujoco.mj_step(scene.model, scene.data)
    mujoco.mj_forward(scene.model, scene.data)
    T_end = scene.object_pose(name)
    dt, dr = pose_error(T_wo, T_end)
    return SettleResult(np.asarray(T_wo), T_end, dt, dr, pen, touching(scene, name))
