"""Scene layout from a manifest scene: build the assets, place the anchor, seed the target's start.

Goal scenes hold a fixed ``anchor`` (placed by its relation's ``place_anchor``, with a
wall when the relation needs one) and a free ``target`` that starts resting on the
table in front of or beside the anchor (the camera looks from +x), clear of it.
Grasp scenes hold one free ``object`` near the origin. Every random choice comes
from ``numpy.random.default_rng(scene.seed)``, so a layout is deterministic.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..assets.asset import Asset
from ..assets.fixtures import Table, Wall
from ..assets.registry import build_asset
from ..assets.relations import get_relation
from ..errors import SimulationError
from ..geometry.se3 import make_T, rot_z, transform_points
from ..manifest.scene_manifest import Scene
from .scene import SceneLayout, SceneObject, SimScene, compile_scene

# Distance kept between the target's and the anchor's collision geometry at the start [m].
START_CLEARANCE = 0.02
# Extra gap beyond touching footprints when proposing start positions: [min, max] [m].
START_GAP = (0.03, 0.12)
# Start directions around the anchor, measured from +x (towards the camera) [deg].
START_BEARING = 100.0
# The start footprint keeps this far inside the table edge [m].
TABLE_MARGIN = 0.04
MAX_START_TRIES = 200


def resting_pose(asset: Asset, yaw: float, xy: np.ndarray) -> np.ndarray:
    """``T_wo`` of ``asset`` in its ``rest_rotation``, turned by ``yaw`` [rad] about world z,
    with its footprint centre at ``xy`` [m] and its lowest point on the table (z = 0).

    The lowest point is taken over the visual mesh and the collision hulls, so
    neither sinks into the table.
    """
    R = rot_z(yaw) @ asset.rest_rotation
    pts = np.concatenate([asset.mesh.vertices] + [h.vertices for h in asset.collision], axis=0) @ R.T
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo[:2] + hi[:2])
    t = np.array([xy[0] - centre[0], xy[1] - centre[1], -lo[2]])
    return make_T(R, t)


def _footprint(asset: Asset, T_wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World xy bounds (min ``(2,)``, max ``(2,)``) of the asset's visual mesh at ``T_wo``."""
    p = transform_points(T_wo, asset.mesh.vertices)
    return p[:, :2].min(axis=0), p[:, :2].max(axis=0)


def _collision_geoms(sim: SimScene, name: str) -> list[int]:
    """Colliding geoms of the thing with segmentation name ``name`` (an object, ``wall``, ``table``)."""
    sid = sim.object_ids[name]
    return [g for g in range(sim.model.ngeom) if sim.geom_object_id[g] == sid and sim.model.geom_contype[g]]


def _min_distance(sim: SimScene, a: str, b: str, distmax: float) -> float:
    """Smallest signed distance [m] between the collision geoms of ``a`` and ``b`` (capped at ``distmax``)."""
    m, d = sim.model, sim.data
    mujoco.mj_kinematics(m, d)
    ga, gb = _collision_geoms(sim, a), _collision_geoms(sim, b)
    best = distmax
    for i in ga:
        for j in gb:
            best = min(best, float(mujoco.mj_geomDistance(m, d, i, j, distmax, None)))
    return best


def _table_for(wall: Wall | None) -> Table:
    """The table; with a wall its back edge stops at the wall's front face."""
    t = Table()
    if wall is None:
        return t
    return Table(size_x=t.size_x, size_y=t.size_y, thickness=t.thickness, x=wall.x + t.size_x / 2, y=t.y)


def _target_start(
    target: Asset, anchor: Asset, T_wa: np.ndarray, table: Table, wall: Wall | None, rng: np.random.Generator,
    scene_id: str,
) -> np.ndarray:
    """Samples a resting start pose of the target, clear of the anchor (checked with MuJoCo)."""
    a_lo, a_hi = _footprint(anchor, T_wa)
    a_centre = 0.5 * (a_lo + a_hi)
    a_radius = 0.5 * float(np.linalg.norm(a_hi - a_lo))
    probe = resting_pose(target, 0.0, np.zeros(2))
    t_lo, t_hi = _footprint(target, probe)
    t_radius = 0.5 * float(np.linalg.norm(t_hi - t_lo))
    x_min = table.x - table.size_x / 2 + TABLE_MARGIN + t_radius
    x_max = table.x + table.size_x / 2 - TABLE_MARGIN - t_radius
    y_min = table.y - table.size_y / 2 + TABLE_MARGIN + t_radius
    y_max = table.y + table.size_y / 2 - TABLE_MARGIN - t_radius
    if wall is not None:
        x_min = max(x_min, wall.x + TABLE_MARGIN + t_radius)

    sim: SimScene | None = None
    for _ in range(MAX_START_TRIES):
        yaw = rng.uniform(0.0, 2.0 * np.pi)
        bearing = np.radians(rng.uniform(-START_BEARING, START_BEARING))
        gap = rng.uniform(*START_GAP)
        # Footprint radii are bounding circles: on the diagonal they overlap less,
        # so the MuJoCo check below is what decides.
        r = 0.6 * (a_radius + t_radius) + gap
        xy = a_centre + r * np.array([np.cos(bearing), np.sin(bearing)])
        if not (x_min <= xy[0] <= x_max and y_min <= xy[1] <= y_max):
            continue
        T_wo = resting_pose(target, yaw, xy)
        if sim is None:
            layout = SceneLayout([SceneObject("anchor", anchor, T_wa, fixed=True), SceneObject("target", target, T_wo)],
                                 table=table, wall=wall)
            sim = compile_scene(layout)
        sim.set_object_pose("target", T_wo)
        if _min_distance(sim, "target", "anchor", 2 * START_CLEARANCE) < START_CLEARANCE:
            continue
        if wall is not None and _min_distance(sim, "target", "wall", 2 * START_CLEARANCE) < START_CLEARANCE:
            continue
        return T_wo
    raise SimulationError(
        f"scene '{scene_id}': found no start pose of the target clear of the anchor in {MAX_START_TRIES} tries"
    )


def scene_layout(scene: Scene, cache_dir: str | None = None) -> SceneLayout:
    """Builds the ``SceneLayout`` of a manifest scene.

    Args:
        scene: a validated manifest scene.
        cache_dir: convex-decomposition cache (see ``build_asset``).

    Returns:
        Goal scenes: ``[anchor (fixed), target (free)]`` on the table, with a wall if
        the relation needs one. Grasp scenes: ``[object (free)]`` near the origin.
    """
    rng = np.random.default_rng(scene.seed)
    target = build_asset(scene.target.asset, scene.target.params, cache_dir=cache_dir)
    if scene.task == "grasp":
        yaw = rng.uniform(0.0, 2.0 * np.pi)
        xy = rng.uniform(-0.02, 0.02, size=2)
        T_wo = resting_pose(target, yaw, xy)
        return SceneLayout([SceneObject("object", target, T_wo)], table=Table())

    assert scene.anchor is not None and scene.relation is not None  # a validated goal scene has both
    anchor = build_asset(scene.anchor.asset, scene.anchor.params, cache_dir=cache_dir)
    rel = get_relation(scene.relation)
    wall = Wall() if rel.needs_wall else None
    table = _table_for(wall)
    T_wa = np.asarray(rel.place_anchor(anchor), dtype=float)
    if T_wa.shape != (4, 4):
        raise SimulationError(f"scene '{scene.id}': relation '{rel.name}' placed the anchor with a {T_wa.shape} pose")
    T_wo = _target_start(target, anchor, T_wa, table, wall, rng, scene.id)
    return SceneLayout(
        [SceneObject("anchor", anchor, T_wa, fixed=True), SceneObject("target", target, T_wo)],
        table=table, wall=wall,
    )
