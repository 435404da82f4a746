"""The turns render-and-compare tries: about the object's axes and its surface's principal axes.

Poses related by a (near-)symmetry of the shape fit the depth equally (a mug turned about
its body axis, a tube flipped end over end); turning a hypothesis about these axes reaches them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ...assets.asset import Asset
from ...geometry.se3 import make_T


def principal_axes(asset: Asset) -> tuple[np.ndarray, np.ndarray]:
    """``(centre (3,), axes (3, 3) columns)``: mean and principal directions of the target's surface (object frame)."""
    p = asset.sample_surface(4000, seed=0)
    _, v = np.linalg.eigh(np.cov(p.T))
    return p.mean(axis=0), v


def turn_axes(asset: Asset, min_deg: float = 10.0, min_offset: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """``(centres (3, K), axes (3, K))`` columns: the object frame's axes (through its origin) and the
    surface's principal axes (through the surface centre).

    Asset frames put axes of (near-)symmetry on x, y or z through the origin (a mug's cup
    axis), but not always: the principal axes add the shape's own. A principal axis is left
    out only where it repeats an object axis: within ``min_deg`` of it and through a centre
    within ``min_offset`` [m] of that axis (a tube's origin is its bottom, so a half turn
    about its x axis through the origin is not the end-over-end flip about its middle).
    """
    c, v = principal_axes(asset)
    axes = [np.eye(3)[:, k] for k in range(3)]
    centres = [np.zeros(3)] * 3
    for k in range(3):
        a = v[:, k]
        repeats = [abs(float(a @ b)) >= np.cos(np.radians(min_deg))
                   and np.linalg.norm(np.cross(c - o, b)) < min_offset for b, o in zip(axes, centres, strict=True)]
        if not any(repeats):
            axes.append(a)
            centres.append(c)
    return np.stack(centres, axis=1), np.stack(axes, axis=1)


def turns(centres: np.ndarray, axes: np.ndarray, step_deg: float) -> list[np.ndarray]:
    """``(4, 4)`` object-frame turns: the identity, then multiples of ``step_deg`` about each axis.

    A turn by ``R`` about an axis through ``c`` is ``[R | c - R c]``; a pose ``T`` turned is ``T @ D``.
    """
    angles = np.radians(np.arange(step_deg, 360.0 - 1e-6, step_deg))
    return [make_T()] + [make_T(R, centres[:, k] - R @ centres[:, k])
                         for k in range(axes.shape[1]) for a in angles
                         for R in [Rotation.from_rotvec(a * axes[:, k]).as_matrix()]]


def half_turns(centres: np.ndarray, axes: np.ndarray) -> list[np.ndarray]:
    """``(4, 4)`` object-frame half turns about each axis (the flips of a pose, ``T @ D``)."""
    out = []
    for k in range(axes.shape[1]):
        R, c = Rotation.from_rotvec(np.pi * axes[:, k]).as_matrix(), centres[:, k]
        out.append(make_T(R, c - R @ c))
    return out
