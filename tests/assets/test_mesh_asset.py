"""The ``mesh`` asset kind: user mesh files, scale, mass, decomposition, sidecar annotations, errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import yaml

import imengine_core  # noqa: F401
from imengine_core.assets.mesh_asset import DEFAULT_DENSITY, load_mesh_file
from imengine_core.assets.registry import build_asset, validate_params
from imengine_core.errors import AssetError
from imengine_core.geometry.se3 import make_T
from imengine_core.sim.scene import SceneLayout, SceneObject, compile_scene
from imengine_core.sim.settle import settle


def _l_block() -> trimesh.Trimesh:
    """A non-convex L-shaped block [mm]: 60 x 40 x 20 with a 30 x 40 x 30 tower."""
    a = trimesh.creation.box([60.0, 40.0, 20.0], transform=make_T(None, [30.0, 0.0, 10.0]))
    b = trimesh.creation.box([20.0, 40.0, 30.0], transform=make_T(None, [10.0, 0.0, 35.0]))
    return trimesh.boolean.union([a, b], engine="manifold")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshes")
    l_block = _l_block()
    obj, stl = d / "l_block.obj", d / "puck.stl"
    l_block.export(obj)
    trimesh.creation.cylinder(radius=30.0, height=15.0, sections=24).export(stl)
    side = d / "l_block.yaml"
    side.write_text(yaml.safe_dump({
        "points": {"handle_center": [0.01, 0.0, 0.035]},
        "axes": {"handle_axis": [0.0, 2.0, 0.0]},
        "regions": {"tower": {"center": [0.01, 0.0, 0.035], "half_extents": [0.01, 0.02, 0.015], "radius": 0.001}},
        "scalars": {"tower_height": 0.025},
    }))
    open_box = trimesh.creation.box([1.0, 1.0, 1.0])
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)  # one triangle missing
    holed = d / "holed.stl"
    open_box.export(holed)
    empty = d / "empty.obj"
    empty.write_bytes(b"")
    garbage = d / "garbage.stl"
    garbage.write_bytes(np.random.default_rng(0).bytes(333))
    garbage_obj = d / "garbage.obj"
    garbage_obj.write_text("this is not a mesh\n%%%% 12 ab\n")
    return {"obj": obj, "stl": stl, "side": side, "holed": holed, "empty": empty, "garbage": garbage,
            "garbage_obj": garbage_obj, "volume_mm3": l_block.volume}


@pytest.fixture(scope="module")
def l_asset(files, cache_dir):
    return build_asset(
        "mesh", {"path": str(files["obj"]), "scale": 0.001, "density": 800.0, "annotations": str(files["side"])},
        cache_dir=cache_dir,
    )


def test_obj_loads_scaled_with_mass_collisions_and_sidecar(files, l_asset):
    a = l_asset
    assert np.allclose(a.bounds, [[0.0, -0.02, 0.0], [0.06, 0.02, 0.05]], atol=1e-6)  # file frame, mm -> m
    volume = files["volume_mm3"] * 1e-9
    assert np.isclose(a.mass, 800.0 * volume, rtol=1e-6)
    assert len(a.collision) >= 2  # non-convex: CoACD splits it
    hull_volume = sum(h.volume for h in a.collision)
    assert 0.9 * volume < hull_volume < 1.3 * volume
    for h in a.collision:
        assert trimesh.convex.is_convex(h)
    ann = a.annotations
    assert np.allclose(ann.points["handle_center"], [0.01, 0.0, 0.035])  # sidecar: object frame, not rescaled
    assert np.allclose(ann.axes["handle_axis"], [0.0, 1.0, 0.0])  # normalised
    assert ann.scalars["tower_height"] == pytest.approx(0.025)
    assert ann.regions["tower"].contains([0.005, 0.0, 0.03])[0]
    assert not ann.regions["tower"].contains([0.05, 0.0, 0.01])[0]
    # defaults the kind always adds
    assert np.allclose(ann.axes["up"], [0, 0, 1])
    assert ann.regions["body"].contains(a.sample_surface(500)).all()


def test_stl_loads_with_explicit_mass_and_settles(files, cache_dir):
    a = build_asset("mesh", {"path": str(files["stl"]), "scale": 0.002, "mass": 0.25, "rgba": [0.2, 0.4, 0.8, 1.0]},
                    cache_dir=cache_dir)
    assert np.allclose(a.bounds[1] - a.bounds[0], [0.12, 0.12, 0.03], atol=1e-3)
    assert a.mass == pytest.approx(0.25)
    assert a.visual[0].rgba == (0.2, 0.4, 0.8, 1.0)
    zmin = min(h.vertices[:, 2].min() for h in a.collision)
    T = make_T(a.rest_rotation, [0.0, 0.0, -zmin])
    res = settle(compile_scene(SceneLayout([SceneObject("object", a, T)])), "object", T, seconds=1.0)
    assert res.initial_penetration < 1e-3 and res.translation_drift < 5e-3


def test_default_density_and_rest_options(files):
    solid, _ = load_mesh_file(files["stl"], 0.001)
    from imengine_core.assets.registry import get_generator

    gen = get_generator("mesh")
    d = gen.fn(validate_params("mesh", {"path": str(files["stl"]), "scale": 0.001}))
    assert d.mass == pytest.approx(DEFAULT_DENSITY * solid.volume)
    d = gen.fn(validate_params("mesh", {"path": str(files["stl"]), "scale": 0.001, "rest": "y_up"}))
    assert np.allclose(d.rest_rotation @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(d.annotations.axes["up"], [0, 1, 0])  # world up, seen in the object frame
    q = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]  # 90 deg about y
    d = gen.fn(validate_params("mesh", {"path": str(files["stl"]), "scale": 0.001, "rest": q}))
    assert np.allclose(d.rest_rotation @ [0, 0, 1], [1, 0, 0], atol=1e-9)


def test_bad_params_are_clear_errors(files):
    with pytest.raises(AssetError, match="mass or density"):
        validate_params("mesh", {"path": str(files["stl"]), "mass": 1.0, "density": 100.0})
    with pytest.raises(AssetError, match="scale"):
        validate_params("mesh", {"path": str(files["stl"]), "scale": -1.0})
    with pytest.raises(AssetError, match="path"):
        validate_params("mesh", {"scale": 1.0})


@pytest.mark.parametrize("which", ["missing", "empty", "garbage", "garbage_obj", "holed"])
def test_bad_files_raise_asset_error_naming_the_file(files, tmp_path, which):
    path = tmp_path / "nowhere.obj" if which == "missing" else files[which]
    with pytest.raises(AssetError) as e:
        build_asset("mesh", {"path": str(path)})
    assert path.name in str(e.value)
    if which == "holed":
        assert "watertight" in str(e.value)


def test_bad_sidecar_names_the_file(files, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("points: {a: [1, 2]}\nwhatever: 3\n")
    with pytest.raises(AssetError, match="bad.yaml"):
        build_asset("mesh", {"path": str(files["stl"]), "annotations": str(bad)})
    with pytest.raises(AssetError, match="missing.yaml"):
        build_asset("mesh", {"path": str(files["stl"]), "annotations": str(tmp_path / "missing.yaml")})


@pytest.mark.parametrize("ext", ["ply", "glb"])
def test_other_formats_load(tmp_path, ext):
    m = trimesh.creation.icosphere(subdivisions=2, radius=2.0)
    path = tmp_path / f"ball.{ext}"
    m.export(path)
    solid, _ = load_mesh_file(path, scale=0.01)
    assert solid.is_watertight
    assert solid.volume == pytest.approx(m.volume * 1e-6, rel=1e-6)
