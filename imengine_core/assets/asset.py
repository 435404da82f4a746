"""Asset value types: what a generator designs and what the simulator consumes.

All geometry is in the object frame O of the asset, in [m]. The object frame is
the asset's canonical upright frame (z up); ``rest_rotation`` says how the
asset lies when it rests on a table (``R_wo`` before a yaw about world z).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh

from .primitives import concatenate


@dataclass(frozen=True)
class Region:
    """A functional region on an object (trigger, stem, grip…), in the object frame.

    The region is the set of points within ``radius`` [m] of an oriented box with
    centre ``center``, half extents ``half_extents`` and axes ``R`` (columns), so a
    thin sheet or a line segment can be described with zero half extents.
    """

    center: np.ndarray
    half_extents: np.ndarray
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    radius: float = 0.0

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] of points ``(N, 3)`` to the region (0 inside)."""
        p = np.atleast_2d(np.asarray(p, dtype=float))
        local = (p - self.center) @ self.R
        excess = np.maximum(np.abs(local) - self.half_extents, 0.0)
        return np.maximum(np.linalg.norm(excess, axis=1) - self.radius, 0.0)

    def contains(self, p: np.ndarray, tol: float = 0.0) -> np.ndarray:
        return self.distance(p) <= tol

    def to_dict(self) -> dict:
        return {
            "center": self.center.tolist(),
            "half_extents": self.half_extents.tolist(),
            "R": self.R.tolist(),
            "radius": float(self.radius),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Region":
        return cls(
            center=np.asarray(d["center"], dtype=float),
            half_extents=np.asarray(d.get("half_extents", [0.0, 0.0, 0.0]), dtype=float),
            R=np.asarray(d.get("R", np.eye(3)), dtype=float),
            radius=float(d.get("radius", 0.0)),
        )


@dataclass
class Annotations:
    """Semantic annotations in the object frame.

    Attributes:
        points: named points ``(3,)`` [m] (``handle_center``, ``hook_tip``…).
        axes: named unit vectors ``(3,)`` (``handle_axis``, ``bottle_axis``…).
        regions: named functional regions (``trigger``, ``grip``, ``stem``…).
        scalars: named numbers (``rail_gap`` [m], ``branch_radius`` [m]…).
    """

    points: dict[str, np.ndarray] = field(default_factory=dict)
    axes: dict[str, np.ndarray] = field(default_factory=dict)
    regions: dict[str, Region] = field(default_factory=dict)
    scalars: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "points": {k: np.asarray(v).tolist() for k, v in self.points.items()},
            "axes": {k: np.asarray(v).tolist() for k, v in self.axes.items()},
            "regions": {k: r.to_dict() for k, r in self.regions.items()},
            "scalars": {k: float(v) for k, v in self.scalars.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Annotations":
        return cls(
            points={k: np.asarray(v, dtype=float) for k, v in (d.get("points") or {}).items()},
            axes={k: _unit(v) for k, v in (d.get("axes") or {}).items()},
            regions={k: Region.from_dict(v) for k, v in (d.get("regions") or {}).items()},
            scalars={k: float(v) for k, v in (d.get("scalars") or {}).items()},
        )


@dataclass
class VisualPart:
    """One rendered piece of an asset: a mesh with a colour or a texture.

    Attributes:
        mesh: triangle mesh in the object frame. When ``texture`` is set, the mesh
            must carry per-vertex UVs in ``mesh.visual.uv`` (see ``primitives.with_uv``).
        rgba: base colour in ``[0, 1]``.
        texture: optional ``(H, W, 3) uint8`` image mapped by the UVs.
    """

    mesh: trimesh.Trimesh
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    texture: np.ndarray | None = None


@dataclass
class CollisionPart:
    """A piece of collision geometry as a generator designs it.

    ``convex=True`` promises the mesh is convex (a box, a cylinder, a capsule
    segment): it is used as is. Otherwise the piece is convex-decomposed with CoACD.
    """

    mesh: trimesh.Trimesh
    convex: bool = False


@dataclass
class AssetDesign:
    """What a generator returns: geometry, mass and annotations, before decomposition."""

    visual: list[VisualPart]
    collision: list[CollisionPart]
    mass: float
    annotations: Annotations = field(default_factory=Annotations)
    rest_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))


@dataclass
class Asset:
    """A ready-to-simulate asset.

    Attributes:
        kind: generator name (``mug``, ``dish_rack_1``, ``mesh``…).
        params: the validated generator parameters.
        key: content hash of (generator, generator source, params).
        visual: rendered parts.
        collision: convex pieces ``trimesh.Trimesh`` in the object frame.
        mass: total mass in [kg].
        annotations: semantic annotations.
        rest_rotation: ``(3, 3)`` orientation in which the asset rests on a table.
    """

    kind: str
    params: dict
    key: str
    visual: list[VisualPart]
    collision: list[trimesh.Trimesh]
    mass: float
    annotations: Annotations
    rest_rotation: np.ndarray

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """All visual parts as one mesh (object frame), for sampling and templates."""
        meshes = [p.mesh for p in self.visual]
        out = concatenate([trimesh.Trimesh(m.vertices, m.faces, process=False) for m in meshes])
        return out

    @cached_property
    def bounds(self) -> np.ndarray:
        """``(2, 3)`` axis-aligned bounds of the visual mesh in the object frame."""
        return self.mesh.bounds

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` points ``(n, 3)`` sampled uniformly on the visual surface."""
        pts, _ = trimesh.sample.sample_surface(self.mesh, n, seed=seed)
        return np.asarray(pts)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if n == 0:
        raise ValueError("axis annotation must be non-zero")
    return v / n
