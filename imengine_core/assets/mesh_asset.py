"""User-supplied meshes (OBJ/STL/PLY/GLB) as assets.

The ``mesh`` kind loads any file trimesh reads, scales it and hands its geometry
to the registry, which convex-decomposes it with CoACD (``convex=False``) and
caches the pieces by mesh content like the procedural assets.

Object frame: the file's own frame, scaled by ``scale`` (no re-centring), so that
annotations written for the file keep their meaning. ``rest`` says which way is up
for the file: ``upright`` (the default: the file's +z is up), ``y_up`` (the file's
+y is up, the glTF convention) or a quaternion ``[w, x, y, z]`` giving
``rest_rotation``. Callers place the asset's lowest point on the table.

Mass: exactly one of ``mass`` [kg] and ``density`` [kg/m^3] may be given; when
neither is, the density is ``DEFAULT_DENSITY`` (500 kg/m^3, a light wood or a
hollow plastic part) times the mesh volume.

Annotations: an optional sidecar YAML file with ``points``, ``axes``, ``regions``
and ``scalars`` as ``Annotations.from_dict`` reads them, in the object frame
(the file's frame after scaling, in metres). The kind always provides
``points.center`` (volume centroid), ``points.bottom_center``, ``axes.up`` and a
``regions.body`` box around the whole mesh; sidecar entries override them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
import yaml
from pydantic import Field, model_validator

from ..errors import AssetError
from ..geometry.se3 import R_from_quat_wxyz, rot_x
from .asset import Annotations, AssetDesign, CollisionPart, Region, VisualPart
from .registry import AssetParams, register

DEFAULT_DENSITY = 500.0  # [kg/m^3] used when neither mass nor density is given
SUPPORTED_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")


def region_from_points(points: np.ndarray, pad: float = 0.0) -> Region:
    """The tight oriented box (trimesh's minimum-volume OBB) around ``points``.

    Args:
        points: ``(N, 3)`` points [m], e.g. the vertices of one visual part.
        pad: margin [m] added around the box (``Region.radius``).

    Returns:
        A ``Region`` containing every point of ``points``' convex hull.
    """
    pts = np.asarray(points, dtype=float)
    to_origin, extents = trimesh.bounds.oriented_bounds(pts)
    T = np.linalg.inv(to_origin)
    return Region(center=T[:3, 3].copy(), half_extents=np.asarray(extents) / 2.0, R=T[:3, :3].copy(), radius=pad)


def surface_region(
    mesh: trimesh.Trimesh, occluders: Sequence[trimesh.Trimesh] = (), pad: float = 0.002, n: int = 4000, seed: int = 0
) -> Region:
    """The oriented box around the exposed surface of one part of a multi-part object.

    Samples ``n`` points on ``mesh``, drops those buried inside any of the
    watertight ``occluders`` (the neighbouring parts it is sunk into), and fits
    ``region_from_points`` to the rest, so a handle's region stops where it
    enters the body instead of following its hidden end.

    Args:
        mesh: the part [m], object frame.
        occluders: watertight meshes of the other parts.
        pad: margin [m] (``Region.radius``); covers the gaps between samples.
        n: number of surface samples.
        seed: sampling seed (deterministic regions).
    """
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    pts = np.vstack([np.asarray(pts), np.asarray(mesh.vertices)])
    keep = ~points_inside(occluders, pts)
    if keep.sum() < 4:
        raise AssetError("part is entirely buried in its neighbours; no exposed surface for its region")
    return region_from_points(pts[keep], pad=pad)


def points_inside(meshes: Sequence[trimesh.Trimesh], pts: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: which points lie inside any of the watertight ``meshes`` (Open3D ray casting)."""
    inside = np.zeros(len(pts), dtype=bool)
    if not meshes:
        return inside
    import open3d as o3d

    # ``type: ignore``s on ``o3d.core.Tensor(array)``: open3d's stub makes its optional dtype and device required.
    q = o3d.core.Tensor(np.asarray(pts, dtype=np.float32))  # type: ignore[call-overload]
    # One scene per mesh: occupancy over a scene of overlapping meshes counts
    # crossings of all of them together, which is wrong where they overlap.
    for m in meshes:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, dtype=np.float32)),  # type: ignore[call-overload]
            o3d.core.Tensor(np.asarray(m.faces, dtype=np.uint32)),  # type: ignore[call-overload]
        )
        inside |= scene.compute_occupancy(q).numpy() > 0.5
    return inside


class MeshParams(AssetParams):
    """Params of a user mesh. ``path`` and ``annotations`` are absolute after manifest loading."""

    path: str
    scale: float = Field(1.0, gt=0.0, le=1000.0)
    mass: float | None = Field(None, gt=0.0, le=1000.0)
    density: float | None = Field(None, gt=0.0, le=30000.0)
    annotations: str | None = None
    rgba: tuple[float, float, float, float] | None = None
    rest: Literal["upright", "y_up"] | tuple[float, float, float, float] = "upright"

    @model_validator(mode="after")
    def _one_mass_source(self) -> "MeshParams":
        if self.mass is not None and self.density is not None:
            raise ValueError("give either mass or density, not both")
        if self.rgba is not None and not all(0.0 <= c <= 1.0 for c in self.rgba):
            raise ValueError("rgba components must lie in [0, 1]")
        if isinstance(self.rest, tuple) and np.linalg.norm(self.rest) < 1e-9:
            raise ValueError("rest quaternion must be non-zero")
        return self


def load_mesh_file(
    path: str | Path, scale: float = 1.0
) -> tuple[trimesh.Trimesh, tuple[trimesh.Trimesh, np.ndarray] | None]:
    """Reads a watertight triangle mesh from ``path`` and scales it.

    Args:
        path: an OBJ/STL/PLY/GLB/glTF/OFF file.
        scale: factor from file units to metres.

    Returns:
        ``(solid, textured)``: the watertight mesh in the object frame [m] (vertices
        merged by position) and, when the file carries a texture with UVs, the
        mesh with its UVs and the ``(H, W, 3) uint8`` image (else ``None``).

    Raises:
        AssetError: naming the file, when it is missing, unreadable, empty or not watertight.
    """
    p = Path(path)
    if not p.is_file():
        raise AssetError(f"mesh file not found: {p}")
    if p.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise AssetError(f"mesh file {p}: unsupported format '{p.suffix}'; supported: {', '.join(SUPPORTED_SUFFIXES)}")
    if p.stat().st_size == 0:
        raise AssetError(f"mesh file {p} is empty")
    try:
        loaded = trimesh.load(str(p), force="mesh", process=True)
    except Exception as e:  # noqa: BLE001 — trimesh raises many types for garbage input; all become AssetError
        raise AssetError(f"mesh file {p} could not be read: {type(e).__name__}: {e}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise AssetError(f"mesh file {p} contains no triangles")
    texture = _texture_of(loaded)
    # Watertightness is a property of the geometry: texture seams split vertices in
    # the loaded mesh, so it is checked on a copy merged by position only.
    solid = trimesh.Trimesh(np.asarray(loaded.vertices), np.asarray(loaded.faces), process=True)
    if not solid.is_watertight:
        raise AssetError(
            f"mesh file {p} is not watertight (open or non-manifold surface); "
            "a closed surface is needed for volume, mass and convex decomposition"
        )
    textured = loaded.copy() if texture is not None else None
    if solid.volume < 0:  # consistently inward-facing: flip once
        solid.invert()
        if textured is not None:
            textured.invert()
    if solid.volume <= 0:
        raise AssetError(f"mesh file {p} encloses no volume")
    solid.apply_scale(float(scale))
    if textured is not None:
        assert texture is not None  # ``textured`` exists only with a texture
        textured.apply_scale(float(scale))
        return solid, (textured, texture)
    return solid, None


def _texture_of(mesh: trimesh.Trimesh) -> np.ndarray | None:
    vis = mesh.visual
    uv = getattr(vis, "uv", None)
    mat = getattr(vis, "material", None)
    img = getattr(mat, "image", None) if mat is not None else None
    if img is None and mat is not None:
        img = getattr(mat, "baseColorTexture", None)
    if uv is None or img is None or len(uv) != len(mesh.vertices):
        return None
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


def _rest_rotation(rest) -> np.ndarray:
    if rest == "upright":
        return np.eye(3)
    if rest == "y_up":
        return rot_x(np.pi / 2)  # the file's +y becomes world +z
    q = np.asarray(rest, dtype=float)
    return R_from_quat_wxyz(q / np.linalg.norm(q))


def load_sidecar(path: str | Path) -> Annotations:
    """Annotations from a sidecar YAML file (``points``, ``axes``, ``regions``, ``scalars``).

    Raises:
        AssetError: naming the file when it is missing or malformed.
    """
    p = Path(path)
    if not p.is_file():
        raise AssetError(f"annotation file not found: {p}")
    try:
        raw = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise AssetError(f"annotation file {p}: not valid YAML: {e}") from None
    raw = raw or {}
    if not isinstance(raw, dict):
        raise AssetError(f"annotation file {p}: expected a mapping, got {type(raw).__name__}")
    unknown = set(raw) - {"points", "axes", "regions", "scalars"}
    if unknown:
        raise AssetError(f"annotation file {p}: unknown keys {sorted(unknown)}; "
                         "allowed: points, axes, regions, scalars")
    try:
        return Annotations.from_dict(raw)
    except (KeyError, TypeError, ValueError) as e:
        raise AssetError(f"annotation file {p}: bad entry: {type(e).__name__}: {e}") from None


@register("mesh", MeshParams, role="any", description="A user mesh file (OBJ/STL/PLY/GLB), convex-decomposed.")
def mesh_asset(p: MeshParams) -> AssetDesign:
    """A user-supplied mesh file as an asset (see the module docstring for frames and mass)."""
    mesh, textured = load_mesh_file(p.path, p.scale)
    R_rest = _rest_rotation(p.rest)
    if p.mass is not None:
        mass = p.mass
    else:
        mass = (p.density if p.density is not None else DEFAULT_DENSITY) * float(mesh.volume)
    up = R_rest.T @ np.array([0.0, 0.0, 1.0])  # world up seen in the object frame
    heights = mesh.vertices @ up
    centroid = np.asarray(mesh.center_mass)
    bottom = centroid - (centroid @ up - heights.min()) * up
    ann = Annotations(
        points={"center": centroid, "bottom_center": bottom},
        axes={"up": up},
        regions={"body": region_from_points(mesh.vertices, pad=0.002)},
    )
    if p.annotations is not None:
        side = load_sidecar(p.annotations)
        ann.points.update(side.points)
        ann.axes.update(side.axes)
        ann.regions.update(side.regions)
        ann.scalars.update(side.scalars)
    if textured is not None and p.rgba is None:
        visual = VisualPart(mesh=textured[0], rgba=(1.0, 1.0, 1.0, 1.0), texture=textured[1])
    else:
        visual = VisualPart(mesh=mesh, rgba=p.rgba or (0.7, 0.7, 0.7, 1.0))
    return AssetDesign(
        visual=[visual],
        collision=[CollisionPart(mesh, convex=False)],
        mass=float(mass),
        annotations=ann,
        rest_rotation=R_rest,
    )
