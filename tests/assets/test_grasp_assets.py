"""Grasp-synthesis objects: sampled shapes, sizes, masses, functional regions, rest stability."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import imengine_core  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from imengine_core.assets.mesh_asset import points_inside
from imengine_core.assets.registry import build_asset, get_generator, registry
from imengine_core.geometry.se3 import make_T
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.sim.settle import settle

KINDS = ("paper_cup", "power_drill", "spray_bottle", "trigger_sprayer", "wine_glass")
N_SAMPLES = 8
# (height [m], mass [kg]) ranges of real objects of each category.
SIZE_MASS = {
    "paper_cup": ((0.07, 0.12), (0.005, 0.016)),
    "power_drill": ((0.17, 0.27), (1.2, 1.8)),
    "spray_bottle": ((0.15, 0.26), (0.3, 0.8)),
    "trigger_sprayer": ((0.22, 0.32), (0.3, 0.8)),
    "wine_glass": ((0.14, 0.23), (0.1, 0.26)),
}
# region -> visual parts whose whole exposed surface it must cover
COVER = {
    "paper_cup": {"rim": ["rim"], "upper_body": ["rim"]},
    "power_drill": {"trigger": ["trigger"], "handle": ["handle"], "body": ["body"], "chuck": ["chuck"],
                    "battery": ["battery"]},
    "spray_bottle": {"pump_button": ["pump_head"], "nozzle": ["nozzle"], "body": ["body"], "neck": ["collar"]},
    "trigger_sprayer": {"trigger": ["trigger"], "neck_grip": ["neck"], "body": ["body"], "head": ["head"],
                        "nozzle": ["nozzle"]},
    "wine_glass": {"stem": ["stem"], "bowl": ["bowl"], "base": ["base"]},
}
# region -> part: a height band of the part; the part's surface within the band must be covered
BAND = {
    "paper_cup": {"base": "body", "body": "body", "upper_body": "body"},
    "wine_glass": {"lower_bowl": "bowl"},
}
# regions of different parts that must not describe the same surface
DISTINCT = {
    "paper_cup": [("base", "rim"), ("base", "upper_body"), ("base", "body")],
    "power_drill": [("trigger", "handle"), ("trigger", "body"), ("handle", "body"), ("handle", "battery"),
                    ("chuck", "body"), ("battery", "body")],
    "spray_bottle": [("pump_button", "body"), ("pump_button", "neck"), ("nozzle", "body"), ("neck", "body")],
    "trigger_sprayer": [("trigger", "neck_grip"), ("trigger", "head"), ("trigger", "body"), ("neck_grip", "body"),
                        ("head", "body")],
    "wine_glass": [("stem", "base"), ("stem", "bowl"), ("base", "bowl"), ("lower_bowl", "base"),
                   ("lower_bowl", "stem")],
}
# (point, part) pairs: annotated points that lie on a part's surface
POINTS_ON = {
    "paper_cup": [],  # its points are on the axis; checked by height below
    "power_drill": [("trigger_center", "trigger"), ("chuck_tip", "chuck")],
    "spray_bottle": [("button_center", "pump_head"), ("nozzle_tip", "nozzle")],
    "trigger_sprayer": [("trigger_center", "trigger"), ("nozzle_tip", "nozzle")],
    "wine_glass": [("base_center", "base")],
}


def _solid(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """Geometry only, vertices merged by position (UV seams split them)."""
    return trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.faces), process=True)


@pytest.fixture(scope="module")
def designs():
    """kind -> [(params, design, part meshes by name)] for N_SAMPLES sampled param sets."""
    out = {}
    for i, kind in enumerate(KINDS):
        gen = get_generator(kind)
        parts = importlib.import_module(f"imengine_core.assets.grasp.{kind}").PARTS
        rng = np.random.default_rng(100 + i)
        params = [gen.params_model()] + [gen.params_model.sample(rng) for _ in range(N_SAMPLES - 1)]
        rows = []
        for p in params:
            d = gen.fn(p)
            assert len(d.visual) == len(parts)
            rows.append((p, d, {n: _solid(v.mesh) for n, v in zip(parts, d.visual, strict=True)}))
        out[kind] = rows
    return out


def _exposed_samples(meshes: dict[str, trimesh.Trimesh], n: int = 1500, seed: int = 7) -> dict[str, np.ndarray]:
    """Surface samples of each part that are not buried in another part."""
    out = {}
    for name, m in meshes.items():
        pts, _ = trimesh.sample.sample_surface(m, n, seed=seed)
        others = [o for k, o in meshes.items() if k != name]
        out[name] = np.asarray(pts)[~points_inside(others, np.asarray(pts))]
    return out


def test_registered_as_grasp_objects():
    reg = registry()
    for kind in KINDS:
        assert reg[kind].role == "grasp_object"


@pytest.mark.parametrize("kind", KINDS)
def test_sampling_gives_varied_shapes(designs, kind):
    rows = designs[kind]
    assert len({p for p, _, _ in rows}) == N_SAMPLES
    extents = np.array([trimesh.util.concatenate(list(m.values())).extents for _, _, m in rows])
    assert np.all(extents.std(axis=0) > 1e-3), extents  # every dimension varies by > 1 mm


@pytest.mark.parametrize("kind", KINDS)
def test_geometry_watertight_and_realistic(designs, kind):
    (h_lo, h_hi), (m_lo, m_hi) = SIZE_MASS[kind]
    for _p, d, meshes in designs[kind]:
        for name, m in meshes.items():
            assert m.is_watertight, (kind, name)
            assert m.volume > 0, (kind, name)
        for c in d.collision:
            cm = _solid(c.mesh)
            assert cm.is_watertight and cm.volume > 0
            if c.convex:
                assert trimesh.convex.is_convex(cm), kind
        allm = trimesh.util.concatenate(list(meshes.values()))
        assert abs(allm.bounds[0, 2]) < 1e-6  # stands on z = 0 in its own frame
        assert h_lo <= allm.extents[2] <= h_hi, (kind, allm.extents)
        assert m_lo <= d.mass <= m_hi, (kind, d.mass)
        for v in d.visual:
            if v.texture is not None:
                assert v.texture.dtype == np.uint8 and v.texture.shape[2] == 3
                assert len(v.mesh.visual.uv) == len(v.mesh.vertices)


def test_mix_of_textured_and_plain_objects(designs):
    textured = {k: any(v.texture is not None for v in rows[0][1].visual) for k, rows in designs.items()}
    assert any(textured.values()) and not all(textured.values()), textured


@pytest.mark.parametrize("kind", KINDS)
def test_regions_cover_their_parts(designs, kind):
    for _p, d, meshes in designs[kind][:4]:
        regions = d.annotations.regions
        exposed = _exposed_samples(meshes)
        for rname, parts in COVER[kind].items():
            r = regions[rname]
            for part in parts:
                pts = exposed[part]
                assert len(pts) > 50
                covered = r.contains(pts, tol=1e-3).mean()
                assert covered > 0.99, (kind, rname, part, covered)
            if (kind, rname) != ("paper_cup", "upper_body"):  # a part's region is no larger than the part
                obb = meshes[parts[0]].bounding_box_oriented
                assert np.all(np.sort(r.half_extents) <= np.sort(obb.primitive.extents / 2) + 2e-3), (kind, rname)
        for rname, part in BAND.get(kind, {}).items():
            r = regions[rname]
            z0, z1 = r.center[2] - r.half_extents[2], r.center[2] + r.half_extents[2]
            pts = exposed[part]
            pts = pts[(pts[:, 2] >= z0) & (pts[:, 2] <= z1)]
            assert len(pts) > 20, (kind, rname)
            assert r.contains(pts, tol=1e-3).mean() > 0.99, (kind, rname)
        if kind == "paper_cup":  # the wall's whole surface belongs to base, body or upper body
            pts = exposed["body"]
            anywhere = np.zeros(len(pts), bool)
            for rname in ("base", "body", "upper_body"):
                anywhere |= regions[rname].contains(pts, tol=1e-3)
            assert anywhere.all()


@pytest.mark.parametrize("kind", KINDS)
def test_regions_of_different_parts_are_distinct(designs, kind):
    for _p, d, meshes in designs[kind][:4]:
        regions = d.annotations.regions
        allpts = np.vstack(list(_exposed_samples(meshes, n=3000).values()))
        for a, b in DISTINCT[kind]:
            in_a, in_b = regions[a].contains(allpts), regions[b].contains(allpts)
            assert in_a.sum() > 0 and in_b.sum() > 0
            overlap = (in_a & in_b).sum() / min(in_a.sum(), in_b.sum())
            assert overlap < 0.3, (kind, a, b, overlap)
            assert not regions[b].contains(regions[a].center)[0], (kind, a, b)
            assert not regions[a].contains(regions[b].center)[0], (kind, a, b)


@pytest.mark.parametrize("kind", KINDS)
def test_annotated_points_and_axes(designs, kind):
    for _p, d, meshes in designs[kind][:4]:
        ann = d.annotations
        for v in ann.axes.values():
            assert np.isclose(np.linalg.norm(v), 1.0)
        assert np.allclose(ann.axes["up"], [0, 0, 1])
        if kind == "paper_cup":
            top = max(m.bounds[1, 2] for m in meshes.values())
            assert abs(ann.points["rim_center"][2] - top) < 1e-3
        for pname, part in POINTS_ON[kind]:
            m = meshes[part]
            pts, _ = trimesh.sample.sample_surface(m, 20000, seed=1)
            dist, _ = cKDTree(np.vstack([pts, m.vertices])).query(ann.points[pname])
            assert dist < 3e-3, (kind, pname, dist)
        if "trigger_press" in ann.axes:  # pressing moves the finger towards the grip
            to_grip = ann.points["grip_center"] - ann.points["trigger_center"]
            assert ann.axes["trigger_press"] @ to_grip > 0


# Convex-only kinds are checked on two param sets; the CoACD ones on their defaults
# (decompositions are cached on disk, but a cold cache costs seconds per instance).
STABILITY_CASES = [(k, 0) for k in KINDS] + [(k, 3) for k in ("power_drill", "spray_bottle", "trigger_sprayer")]


@pytest.mark.parametrize("kind,index", STABILITY_CASES)
def test_rest_pose_stable_on_table(designs, cache_dir, kind, index):
    params = designs[kind][index][0]
    asset = build_asset(kind, params, cache_dir=cache_dir)
    assert len(asset.collision) >= 1
    vis_lo, vis_hi = asset.bounds
    for h in asset.collision:  # collision pieces stay inside the visual envelope
        assert np.all(h.bounds[0] >= vis_lo - 2e-3) and np.all(h.bounds[1] <= vis_hi + 2e-3)
    R = asset.rest_rotation
    zmin = min((h.vertices @ R.T)[:, 2].min() for h in asset.collision)
    T_wo = make_T(R, [0.0, 0.0, -zmin])
    scene = compile_scene(SceneLayout(objects=[SceneObject("object", asset, T_wo)]))
    res = settle(scene, "object", T_wo, seconds=2.0)
    assert res.initial_penetration < 1e-3
    assert res.translation_drift < 5e-3, res.translation_drift
    assert res.rotation_drift < 3.0, res.rotation_drift
    assert "table" in res.touching
