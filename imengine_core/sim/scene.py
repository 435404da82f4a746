"""Scene assembly with ``mujoco.MjSpec``: table, optional wall, fixed anchor, free target.

World frame W: z up, the table top is the plane z = 0, the camera looks along -x
(so a wall, when present, stands behind the anchor at negative x).

Segmentation ids are fixed: 0 background, 1 table, 2 wall, then the scene's
objects in order (``ObjectIds``). Visual geoms are in group 1 (rendered, no
contact); collision geoms are the asset's convex pieces in group 3 (not
rendered, in contact).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import mujoco
import numpy as np

from ..assets.asset import Asset
from ..assets.fixtures import Table, Wall
from ..errors import SimulationError
from ..geometry.se3 import quat_wxyz_from_R

TABLE_ID = 1
WALL_ID = 2
FIRST_OBJECT_ID = 3
VISUAL_GROUP = 1
COLLISION_GROUP = 3


@dataclass
class SceneObject:
    """An asset placed in the world.

    Attributes:
        name: unique name (``anchor``, ``target``, ``object``).
        asset: the built asset.
        T_wo: ``(4, 4)`` object-to-world pose.
        fixed: ``True`` welds the object to the world (anchors); otherwise a free joint.
    """

    name: str
    asset: Asset
    T_wo: np.ndarray
    fixed: bool = False


@dataclass
class SceneLayout:
    """What is in a scene.

    Attributes:
        objects: the placed assets; their segmentation ids follow this order.
        table: the table, or ``None`` for objects on an empty background (templates).
        wall: an optional wall behind the anchor.
        timestep: physics step [s].
    """

    objects: list[SceneObject]
    table: Table | None = field(default_factory=Table)
    wall: Wall | None = None
    timestep: float = 0.002

    def object_ids(self) -> dict[str, int]:
        """Segmentation ids by name; ids 1 (table) and 2 (wall) stay reserved when absent."""
        ids = {"background": 0}
        if self.table is not None:
            ids["table"] = TABLE_ID
        if self.wall is not None:
            ids["wall"] = WALL_ID
        for i, o in enumerate(self.objects):
            ids[o.name] = FIRST_OBJECT_ID + i
        return ids


def _add_mesh(spec: mujoco.MjSpec, name: str, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None = None):
    mesh = spec.add_mesh(name=name)
    if uv is not None:
        # MuJoCo reads UVs per vertex with v flipped relative to trimesh's convention.
        mesh.uservert = np.asarray(vertices, dtype=np.float32).ravel().tolist()
        mesh.usertexcoord = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1).astype(np.float32).ravel().tolist()
        mesh.userface = np.asarray(faces, dtype=np.int32).ravel().tolist()
        mesh.userfacetexcoord = np.asarray(faces, dtype=np.int32).ravel().tolist()
    else:
        mesh.uservert = np.asarray(vertices, dtype=np.float32).ravel().tolist()
        mesh.userface = np.asarray(faces, dtype=np.int32).ravel().tolist()
    return mesh


def _add_texture(spec: mujoco.MjSpec, name: str, image: np.ndarray):
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise SimulationError(f"texture '{name}' must be (H, W, 3) uint8, got {img.shape}")
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D)
    tex.width, tex.height, tex.nchannel = img.shape[1], img.shape[0], 3
    tex.data = img[::-1].tobytes()  # MuJoCo's 2D textures start at the bottom row
    return tex


def _add_object(spec: mujoco.MjSpec, obj: SceneObject) -> None:
    R, t = obj.T_wo[:3, :3], obj.T_wo[:3, 3]
    body = spec.worldbody.add_body(name=obj.name, pos=t.tolist(), quat=quat_wxyz_from_R(R).tolist())
    if not obj.fixed:
        body.add_freejoint(name=f"{obj.name}_free")
    a = obj.asset
    for i, part in enumerate(a.visual):
        uv = getattr(part.mesh.visual, "uv", None) if part.texture is not None else None
        mesh = _add_mesh(spec, f"{obj.name}_vis{i}", part.mesh.vertices, part.mesh.faces, uv)
        mat = spec.add_material(name=f"{obj.name}_mat{i}", rgba=list(part.rgba))
        if part.texture is not None:
            if uv is None:
                raise SimulationError(f"asset '{a.kind}' visual part {i} has a texture but no UVs")
            _add_texture(spec, f"{obj.name}_tex{i}", part.texture)
            textures = [""] * 10  # mjNTEXROLE
            textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = f"{obj.name}_tex{i}"
            mat.textures = textures
            mat.rgba = [1.0, 1.0, 1.0, part.rgba[3]]
        body.add_geom(
            name=f"{obj.name}_vis{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
            material=mat.name, contype=0, conaffinity=0, group=VISUAL_GROUP, density=0.0,
        )
    volumes = np.array([max(h.volume, 1e-12) for h in a.collision])
    for i, hull in enumerate(a.collision):
        mesh = _add_mesh(spec, f"{obj.name}_col{i}", hull.vertices, hull.faces)
        body.add_geom(
            name=f"{obj.name}_col{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
            group=COLLISION_GROUP, mass=float(a.mass * volumes[i] / volumes.sum()),
            rgba=[0.9, 0.2, 0.2, 0.5], friction=[1.0, 0.01, 0.001],
        )


def build_spec(layout: SceneLayout, offscreen: tuple[int, int] = (1200, 896),
               table_texture: bool = True) -> mujoco.MjSpec:
    """States the scene as an ``MjSpec`` (not compiled), so callers may add cameras or robots.

    ``table_texture=False`` leaves the table's wood texture out (its material keeps the rest): for
    views that never show the table, where uploading the texture is most of a renderer's set-up
    (0.04 s). Everything else, the table's shadow and the clip planes included, is as with it.
    """
    names = [o.name for o in layout.objects]
    if len(set(names)) != len(names):
        raise SimulationError(f"scene object names must be unique, got {names}")
    spec = mujoco.MjSpec()
    spec.modelname = "imengine_scene"
    spec.option.timestep = layout.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.visual.global_.offwidth = int(offscreen[0])
    spec.visual.global_.offheight = int(offscreen[1])
    spec.visual.quality.shadowsize = 4096
    spec.visual.quality.offsamples = 4
    spec.visual.headlight.ambient = [0.30, 0.30, 0.30]
    spec.visual.headlight.diffuse = [0.30, 0.30, 0.30]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 20.0
    # A neutral light-grey studio background instead of black.
    spec.add_texture(
        name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.93, 0.93, 0.93], rgb2=[0.78, 0.78, 0.80], width=256, height=1536,
    )
    wb = spec.worldbody
    # Key light from above and in front (the camera side, +x), casting soft shadows;
    # a weaker fill from the other side so nothing is black.
    wb.add_light(
        name="key", pos=[1.5, 0.9, 2.5], dir=[-0.5, -0.3, -1.0], diffuse=[0.55, 0.55, 0.55],
        specular=[0.15, 0.15, 0.15], castshadow=True,
    )
    wb.add_light(
        name="fill", pos=[1.2, -1.2, 1.8], dir=[-0.4, 0.5, -0.8], diffuse=[0.22, 0.22, 0.22],
        specular=[0.0, 0.0, 0.0], castshadow=False,
    )

    tb = layout.table
    if tb is not None:
        if table_texture:
            _add_texture(spec, "table_tex", _wood_texture())
        # texuniform: the texture repeats per metre, so one tile of planks covers
        # 1 / WOOD_TILES_PER_M [m] regardless of the table's size.
        spec.add_material(
            name="table_mat", textures=_rgb_role("table_tex") if table_texture else [""] * 10,
            texrepeat=[WOOD_TILES_PER_M, WOOD_TILES_PER_M], texuniform=True, specular=0.1, shininess=0.3,
        )
        wb.add_geom(
            name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[tb.size_x / 2, tb.size_y / 2, tb.thickness / 2],
            pos=[tb.x, tb.y, -tb.thickness / 2], material="table_mat", friction=[1.0, 0.01, 0.001],
        )
    if layout.wall is not None:
        w = layout.wall
        wall_y = tb.y if tb is not None else 0.0
        wb.add_geom(
            name="wall", type=mujoco.mjtGeom.mjGEOM_BOX, size=[w.thickness / 2, w.width / 2, w.height / 2],
            pos=[w.x - w.thickness / 2, wall_y, w.height / 2], rgba=list(w.rgba),
        )
    for obj in layout.objects:
        _add_object(spec, obj)
    return spec


def _rgb_role(texname: str) -> list[str]:
    textures = [""] * 10  # mjNTEXROLE
    textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = texname
    return textures


WOOD_TILES_PER_M = 2.5  # one texture tile = 0.4 m of table: 4 planks of 0.1 m


@lru_cache(maxsize=4)  # deterministic and 0.4 s to make: every scene build reuses it (read-only)
def _wood_texture(size: int = 1024, planks: int = 4, seed: int = 7) -> np.ndarray:
    """Deterministic light-wood planks ``(size, size, 3) uint8``: a textured table keeps its edge visible to an editor.

    Planks run along the texture's x axis; each has its own tone, a fine wavy grain
    (about 3 mm per band at 0.4 m per tile) and a dark seam.
    """
    rng = np.random.default_rng(seed)
    y = np.arange(size)[:, None] / size
    x = np.arange(size)[None, :] / size
    plank = np.floor(y * planks).astype(int)
    phase = rng.uniform(0, 2 * np.pi, planks)[plank]
    tone = rng.uniform(0.92, 1.06, planks)[plank]
    # Integer frequencies along x and a periodic (FFT-filtered) streak noise: the tile
    # repeats without a visible seam.
    warp = 0.6 * np.sin(2 * np.pi * (1 * x + phase / 3)) + 0.25 * np.sin(2 * np.pi * (5 * x + phase))
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (130 * y + warp + phase))
    fy, fx = np.fft.fftfreq(size)[:, None] * size, np.fft.fftfreq(size)[None, :] * size
    streaks = np.exp(-(fx / 3.0) ** 2 - (fy / 200.0) ** 2)  # long along x, thin across
    fine = np.real(np.fft.ifft2(np.fft.fft2(rng.normal(0.0, 1.0, (size, size))) * streaks))
    fine /= fine.std() + 1e-12
    shade = tone * (0.86 + 0.09 * grain + 0.03 * np.clip(fine, -2, 2))
    seam = np.abs((y * planks) - np.round(y * planks)) * size / planks < 1.5
    shade = np.where(seam, shade * 0.72, shade)
    base = np.array([0.70, 0.54, 0.37])
    img = base[None, None, :] * shade[..., None]
    out = (np.clip(img, 0, 1) * 255).astype(np.uint8)
    out.setflags(write=False)
    return out


@dataclass
class SimScene:
    """A compiled scene: model, data, and the mapping from geoms to segmentation ids."""

    layout: SceneLayout
    model: mujoco.MjModel
    data: mujoco.MjData
    object_ids: dict[str, int]
    geom_object_id: np.ndarray  # (ngeom,) segmentation id of each geom

    def body_id(self, name: str) -> int:
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            known = [o.name for o in self.layout.objects]
            raise SimulationError(f"no object '{name}' in the scene; objects: {known}")
        return bid

    def object_pose(self, name: str) -> np.ndarray:
        """Current ``T_wo`` of object ``name`` from ``data`` (after ``mj_forward``)."""
        bid = self.body_id(name)
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[bid].reshape(3, 3)
        T[:3, 3] = self.data.xpos[bid]
        return T

    def set_object_pose(self, name: str, T_wo: np.ndarray) -> None:
        """Sets the free joint of ``name`` to ``T_wo`` and zeroes its velocity."""
        bid = self.body_id(name)
        jadr = self.model.body_jntadr[bid]
        if jadr < 0:
            raise SimulationError(f"object '{name}' is fixed; its pose is part of the model")
        qadr, vadr = self.model.jnt_qposadr[jadr], self.model.jnt_dofadr[jadr]
        self.data.qpos[qadr:qadr + 3] = T_wo[:3, 3]
        self.data.qpos[qadr + 3:qadr + 7] = quat_wxyz_from_R(T_wo[:3, :3])
        self.data.qvel[vadr:vadr + 6] = 0.0


def compile_scene(layout: SceneLayout, spec: mujoco.MjSpec | None = None) -> SimScene:
    """Compiles the layout (or a spec built from it and extended) into a ``SimScene``."""
    spec = spec if spec is not None else build_spec(layout)
    try:
        model = spec.compile()
    except Exception as e:  # mujoco raises ValueError with the compiler message
        raise SimulationError(f"MuJoCo could not compile the scene: {e}") from e
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ids = layout.object_ids()
    geom_ids = np.zeros(model.ngeom, dtype=np.int32)
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) or ""
        if name == "table":
            geom_ids[g] = TABLE_ID
        elif name == "wall":
            geom_ids[g] = WALL_ID
        elif body in ids:
            geom_ids[g] = ids[body]
    return SimScene(layout, model, data, ids, geom_ids)
