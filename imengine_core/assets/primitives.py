"""Mesh building blocks for the procedural generators (object frame, metres).

Every function returns a watertight ``trimesh.Trimesh``. Convex pieces
(``box``, ``cylinder``, ``cylinder_between``, ``capsule_between``, ``sphere``) can
be passed to ``CollisionPart(convex=True)`` directly.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import cast

import numpy as np
import trimesh
from trimesh.visual import TextureVisuals

from ..geometry.se3 import make_T


def box(extents, center=(0.0, 0.0, 0.0), R=None) -> trimesh.Trimesh:
    """Box with full ``extents`` ``(3,)`` centred at ``center``."""
    return trimesh.creation.box(extents=extents, transform=make_T(R, center))


def cylinder(radius: float, height: float, center=(0.0, 0.0, 0.0), R=None, sections: int = 32) -> trimesh.Trimesh:
    """Cylinder along the local z axis, centred at ``center``."""
    return trimesh.creation.cylinder(radius=radius, height=height, sections=sections, transform=make_T(R, center))


def _frame_along(d: np.ndarray) -> np.ndarray:
    """A rotation whose z column is the unit vector ``d``."""
    z = d / np.linalg.norm(d)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def cylinder_between(p0, p1, radius: float, sections: int = 24) -> trimesh.Trimesh:
    """Cylinder whose axis runs from ``p0`` to ``p1``."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    return cylinder(radius, float(np.linalg.norm(d)), center=(p0 + p1) / 2, R=_frame_along(d), sections=sections)


def capsule_between(p0, p1, radius: float, count=(12, 12)) -> trimesh.Trimesh:
    """Capsule (cylinder with hemispherical caps) from ``p0`` to ``p1``."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    m = trimesh.creation.capsule(height=float(np.linalg.norm(d)), radius=radius, count=list(count))
    m.apply_transform(make_T(_frame_along(d), (p0 + p1) / 2))
    return m


def sphere(radius: float, center=(0.0, 0.0, 0.0), subdivisions: int = 2) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius).apply_translation(center)


def revolve(profile_rz, sections: int = 48) -> trimesh.Trimesh:
    """Solid of revolution about z from a closed-or-open profile ``(N, 2)`` of ``(r, z)``.

    The profile should start and end on the axis (``r = 0``) for a watertight solid.
    """
    return trimesh.creation.revolve(np.asarray(profile_rz, dtype=float), sections=sections)


def arc_points(center, radius: float, a0: float, a1: float, n: int, u=(1.0, 0.0, 0.0), v=(0.0, 0.0, 1.0)):
    """``n + 1`` points on a circular arc in the plane spanned by unit vectors ``u, v``."""
    c, u, v = np.asarray(center, float), np.asarray(u, float), np.asarray(v, float)
    a = np.linspace(a0, a1, n + 1)
    return c + radius * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)


def polyline_capsules(points, radius: float) -> list[trimesh.Trimesh]:
    """Convex capsules along a polyline: a bent rod (handle loop, hook, hanger wire)."""
    pts = np.asarray(points, dtype=float)
    return [capsule_between(pts[i], pts[i + 1], radius, count=(8, 8)) for i in range(len(pts) - 1)]


def concatenate(meshes: Iterable[trimesh.Trimesh]) -> trimesh.Trimesh:
    """``trimesh.util.concatenate`` of triangle meshes: one mesh (typed so; trimesh annotates the
    result as any ``Geometry``)."""
    return cast(trimesh.Trimesh, trimesh.util.concatenate(meshes))


def union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean union (manifold3d) of watertight meshes."""
    if len(meshes) == 1:
        return meshes[0]
    return trimesh.boolean.union(meshes, engine="manifold")


def difference(a: trimesh.Trimesh, b: list[trimesh.Trimesh] | trimesh.Trimesh) -> trimesh.Trimesh:
    """Boolean difference ``a - b`` (manifold3d)."""
    bs = b if isinstance(b, list) else [b]
    return trimesh.boolean.difference([a, *bs], engine="manifold")


def with_cylindrical_uv(mesh: trimesh.Trimesh, repeat: float = 1.0) -> trimesh.Trimesh:
    """Copy of ``mesh`` with UVs from a cylindrical projection about z (u: angle, v: height).

    Vertices are unmerged (three per face) so faces straddling the seam at angle
    ±pi get continuous UVs instead of smearing the whole texture across one face.
    """
    m = mesh.copy()
    m.unmerge_vertices()
    v = m.vertices
    ang = (np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi)) % 1.0
    fa = ang[m.faces]  # (F, 3)
    wrap = (fa.max(axis=1) - fa.min(axis=1)) > 0.5
    fa[wrap] = np.where(fa[wrap] < 0.5, fa[wrap] + 1.0, fa[wrap])
    ang[m.faces.ravel()] = fa.ravel()
    zmin, zmax = v[:, 2].min(), v[:, 2].max()
    h = (v[:, 2] - zmin) / max(zmax - zmin, 1e-9)
    m.visual = TextureVisuals(uv=np.stack([ang * repeat, h], axis=1))
    return m


def with_box_uv(mesh: trimesh.Trimesh, scale: float = 10.0) -> trimesh.Trimesh:
    """Copy of ``mesh`` with UVs from a planar projection on its two largest extents."""
    m = mesh.copy()
    ext = m.extents
    a, b = np.argsort(ext)[::-1][:2]
    v = m.vertices - m.bounds[0]
    m.visual = TextureVisuals(uv=np.stack([v[:, a] * scale, v[:, b] * scale], axis=1))
    return m


def stripes_texture(c0, c1, n: int = 8, size: int = 256, vertical: bool = False) -> np.ndarray:
    """``(size, size, 3) uint8`` stripes of two RGB colours in ``[0, 1]``."""
    idx = (np.arange(size) * n // size) % 2
    row = np.where(idx[:, None] == 0, np.asarray(c0), np.asarray(c1))
    img = np.repeat(row[None], size, axis=0) if not vertical else np.repeat(row[:, None], size, axis=1)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def checker_texture(c0, c1, n: int = 8, size: int = 256) -> np.ndarray:
    i = (np.arange(size) * n // size)
    mask = (i[:, None] + i[None, :]) % 2 == 0
    img = np.where(mask[..., None], np.asarray(c0), np.asarray(c1))
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def noise_texture(base, amplitude: float = 0.15, seed: int = 0, size: int = 256, blobs: int = 6) -> np.ndarray:
    """Smooth value noise around an RGB ``base`` colour: a wood/plastic-like pattern."""
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(-1, 1, (blobs, blobs))
    x = np.linspace(0, blobs - 1, size)
    # bilinear upsampling of the coarse grid
    i0 = np.floor(x).astype(int).clip(0, blobs - 2)
    t = x - i0
    rows = coarse[i0] * (1 - t)[:, None] + coarse[i0 + 1] * t[:, None]
    field = rows[:, i0] * (1 - t)[None] + rows[:, i0 + 1] * t[None]
    img = np.asarray(base)[None, None, :] * (1 + amplitude * field[..., None])
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)
