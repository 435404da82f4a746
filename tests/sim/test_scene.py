"""Scene assembly: optional table, background, lights, table texture scale."""

from __future__ import annotations

import mujoco
import numpy as np

import imengine_core  # noqa: F401
from imengine_core.assets import primitives as P
from imengine_core.assets.asset import Annotations, Asset, VisualPart
from imengine_core.geometry.se3 import make_T
from imengine_core.sim.scene import (
    FIRST_OBJECT_ID,
    TABLE_ID,
    WALL_ID,
    WOOD_TILES_PER_M,
    SceneLayout,
    SceneObject,
    Wall,
    _wood_texture,
    build_spec,
    compile_scene,
)


def _asset() -> Asset:
    m = P.box([0.05, 0.05, 0.05], center=(0, 0, 0.025))
    return Asset("box", {}, "k", [VisualPart(m)], [m], 0.1, Annotations(), np.eye(3))


def test_ids_with_and_without_table_and_wall():
    objs = [SceneObject("anchor", _asset(), make_T(), fixed=True),
            SceneObject("target", _asset(), make_T(t=[0.1, 0, 0]))]
    full = compile_scene(SceneLayout(objs, wall=Wall()))
    assert full.object_ids == {"background": 0, "table": TABLE_ID, "wall": WALL_ID, "anchor": 3, "target": 4}
    bare = compile_scene(SceneLayout(objs, table=None))
    assert bare.object_ids == {"background": 0, "anchor": FIRST_OBJECT_ID, "target": FIRST_OBJECT_ID + 1}
    assert mujoco.mj_name2id(bare.model, mujoco.mjtObj.mjOBJ_GEOM, "table") == -1
    assert set(np.unique(bare.geom_object_id)) == {3, 4}


def test_background_lights_and_offscreen_buffer():
    spec = build_spec(SceneLayout([SceneObject("anchor", _asset(), make_T(), fixed=True)]), offscreen=(1300, 900))
    model = spec.compile()
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (1300, 900)
    assert mujoco.mjtTexture.mjTEXTURE_SKYBOX in set(model.tex_type)
    assert model.nlight >= 2 and model.light_castshadow.any()


def test_wood_texture_is_fine_grained():
    tex = _wood_texture()
    assert tex.shape == (1024, 1024, 3) and tex.dtype == np.uint8
    # Grain period along the texture's y axis, in metres on the table.
    row = tex[: 1024 // 4 - 8, 512, 0].astype(float)  # inside one plank
    row -= row.mean()
    spectrum = np.abs(np.fft.rfft(row))
    spectrum[0] = 0
    period_px = len(row) / np.argmax(spectrum)
    period_m = period_px / 1024 / WOOD_TILES_PER_M
    assert 1e-3 < period_m < 1e-2
