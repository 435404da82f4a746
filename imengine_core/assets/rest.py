"""Mass properties and resting orientations of bodies made of convex pieces."""

from __future__ import annotations

import numpy as np
import trimesh

from ..errors import AssetError
from .primitives import concatenate


def pieces_com(pieces: list[trimesh.Trimesh]) -> np.ndarray:
    """Centre of mass ``(3,)`` [m] of convex pieces with one density.

    ``sim/scene.py`` gives every collision piece a mass proportional to its
    volume, so this is the centre of mass of the simulated body.
    """
    vol = np.array([max(p.volume, 1e-12) for p in pieces])
    centres = np.array([p.center_mass for p in pieces])
    return (vol[:, None] * centres).sum(axis=0) / vol.sum()


def stable_rest_rotation(
    pieces: list[trimesh.Trimesh], axis: np.ndarray, horizontal: bool = True, max_cos: float = 0.2
) -> np.ndarray:
    """Most probable stable resting orientation ``R_wo`` (3, 3) of a body on a plane.

    The candidates are trimesh's stable poses of the convex hull of the pieces
    (a facet of the hull down, the centre of mass above it); facet poses of a
    polygonal collision hull are what MuJoCo actually rests on.

    Args:
        pieces: convex collision pieces in the object frame.
        axis: ``(3,)`` object axis used to filter the candidates.
        horizontal: keep poses with ``axis`` horizontal (``|z| <= max_cos``),
            otherwise poses with ``axis`` pointing up.
        max_cos: tolerance on the axis' world z component.
    """
    hull = concatenate(pieces).convex_hull
    transforms, probs = trimesh.poses.compute_stable_poses(hull, center_mass=pieces_com(pieces))
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    for T in transforms[np.argsort(probs)[::-1]]:
        az = float((T[:3, :3] @ axis)[2])
        if (horizontal and abs(az) <= max_cos) or (not horizontal and az >= 1.0 - max_cos):
            return np.asarray(T[:3, :3])
    raise AssetError("no stable rest pose with the requested axis orientation")
