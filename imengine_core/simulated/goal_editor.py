"""The simulated goal editor: the offline default, built to be hard.

It stands in for an image-editing model on machines that cannot reach one. Per
edit it

1. samples a physically valid goal ``T_wo`` from the task's relation sampler
   (``assets/relations.py``; ground truth, which only this editor and
   ``evaluation`` may call),
2. depicts it imperfectly: a rotation of angle ~ N(0, σ_R) about a uniformly
   random axis through the target's centre, a translation ~ N(0, σ_t) per axis,
   and a uniform scale of the target's meshes about its object-frame origin,
3. draws the fault modes, each with its probability per edit (anchor altered,
   wrong relation, infeasible goal: penetrating, floating or unstable, image shift;
   ``config.faults``, set by a named difficulty), from a stream of their own
   (``rng.spawn``, mixed with the scene's ``fault_key``), so an edit no fault hits is the
   same at every difficulty, and scenes that share a seed draw their faults independently,
4. rebuilds the scene with the (scaled) target at the depicted pose only, so it
   is removed from its start pose, the anchor and camera unchanged, and renders it,
5. corrupts the image photometrically (exposure, colour cast, blur, noise, JPEG).

What it depicted goes to the sealed evaluation record (``sealed/record.py``)
in the folder the caller gives, never to the ``EditedImage`` fields perception
reads. The sidecar ``{"depth": (H, W) float32}``, the edited scene's true z-depth
(shifted with the image), goes sealed to the same folder (``sealed/sidecar.py``)
and rides along in ``EditedImage.sidecar`` for in-process callers; only the
simulated monocular depth reads it: it has to derive its estimate from the scene
the image shows.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import cv2
import mujoco
import numpy as np

from ..assets.asset import Annotations, Asset, Region, VisualPart
from ..assets.relations import get_relation
from ..edit import photometric
from ..edit.config import FAULTS, EditorConfig, FaultConfig
from ..edit.protocol import EditedImage, EditError
from ..geometry.se3 import make_T, rot_axis_angle, transform_points
from ..sealed.record import EvaluationRecord, write_record
from ..sealed.sidecar import SIDECAR_DEPTH_KEY, write_sidecar
from ..sim.contacts import max_penetration, touching
from ..sim.render import RenderedScene, SceneRenderer
from ..sim.scene import SceneLayout, SceneObject, build_spec, compile_scene

# How far the "penetrate" fault pushes the target towards the anchor at most [m],
# and the step of that search [m] (also the step of raising an "unstable" goal clear).
_PENETRATE_MAX_TRAVEL = 0.25
_PENETRATE_STEP = 0.002
# Placements tried for the "wrong relation" fault before it falls back to the start pose,
# and the margin [px] the placement keeps from the image border.
_WRONG_TRIES = 30
_WRONG_MARGIN_PX = 10


def scaled_asset(asset: Asset, scale: float) -> Asset:
    """A copy of ``asset`` whose visual and collision meshes are scaled by ``scale`` about the origin.

    Texture coordinates are kept; annotation points and regions scale with the
    geometry; mass scales with the volume.
    """
    if scale <= 0:
        raise ValueError(f"scale must be positive, got {scale}")
    visual = []
    for part in asset.visual:
        m = part.mesh.copy()
        m.apply_scale(scale)
        visual.append(VisualPart(mesh=m, rgba=part.rgba, texture=part.texture))
    collision = []
    for hull in asset.collision:
        h = hull.copy()
        h.apply_scale(scale)
        collision.append(h)
    a = asset.annotations
    ann = Annotations(
        points={k: np.asarray(v) * scale for k, v in a.points.items()},
        axes=dict(a.axes),
        regions={
            k: Region(center=r.center * scale, half_extents=r.half_extents * scale, R=r.R, radius=r.radius * scale)
            for k, r in a.regions.items()
        },
        scalars=dict(a.scalars),
    )
    return dataclasses.replace(
        asset, key=f"{asset.key}-x{scale:.6f}", visual=visual, collision=collision,
        mass=asset.mass * scale**3, annotations=ann,
    )


def scene_key(scene_id: str) -> int:
    """A stable 63-bit integer naming a scene (its id's SHA-256), for ``fault_key``."""
    return int.from_bytes(hashlib.sha256(scene_id.encode()).digest()[:8], "little") >> 1


def fault_stream(rng: np.random.Generator, fault_key: int | None = None) -> np.random.Generator:
    """The fault draws' own generator: a child of ``rng`` (``rng`` itself does not move), mixed
    with the scene's ``fault_key`` when given."""
    child = rng.spawn(1)[0]
    if fault_key is None:
        return child
    return np.random.default_rng([int(fault_key), *child.integers(0, 2**32, size=2).tolist()])


def draw_faults(faults: FaultConfig, rng: np.random.Generator) -> list[str]:
    """The fault modes one edit gets: each drawn independently with its probability (``FAULTS`` order)."""
    draws = rng.random(len(FAULTS))
    return [k for k, u in zip(FAULTS, draws, strict=True) if u < getattr(faults, k)]


def _random_axis(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def rotate_about(T: np.ndarray, R: np.ndarray, center_w: np.ndarray) -> np.ndarray:
    """``T`` rotated by ``R`` (world frame) about the world point ``center_w`` ``(3,)``."""
    c = np.asarray(center_w, dtype=float)
    T_delta = make_T(R, c - R @ c)
    return T_delta @ T


def _center_o(asset: Asset) -> np.ndarray:
    return asset.bounds.mean(axis=0)


def shift_image(image: np.ndarray, dx: float, dy: float, border: int) -> np.ndarray:
    """Translates an image by ``(dx, dy)`` [px] (nearest-neighbour, so labels and depth stay valid)."""
    h, w = image.shape[:2]
    M = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(image, M, (w, h), flags=cv2.INTER_NEAREST, borderMode=border)


class SimulatedGoalEditor:
    """Simulated goal editor for one scene.

    Args:
        layout: the scene as rendered in ``s0`` (start pose of the target, fixed anchor).
        relation: the scene's goal relation name.
        record_dir: folder that receives the sealed evaluation record and sidecar.
        config: editor settings (the defaults are the benchmark's difficulty).
        target: name of the target object in ``layout``.
        anchor: name of the anchor object in ``layout``.
        fault_key: an integer naming the scene (``scene_key``), mixed into the fault stream so that
            scenes that share a seed do not share their faults; ``None``: the edit's rng alone.
    """

    name = "simulated"

    def __init__(
        self,
        layout: SceneLayout,
        relation: str,
        record_dir: str | Path,
        config: EditorConfig | None = None,
        target: str = "target",
        anchor: str = "anchor",
        fault_key: int | None = None,
    ):
        names = {o.name: o for o in layout.objects}
        for role, n in (("target", target), ("anchor", anchor)):
            if n not in names:
                raise EditError(f"{role}: no object '{n}' in the layout; objects: {sorted(names)}")
        self.layout = layout
        self.relation = get_relation(relation)
        self.record_dir = Path(record_dir)
        self.config = config or EditorConfig()
        self.fault_key = fault_key
        self.target_name, self.anchor_name = target, anchor
        self._target, self._anchor = names[target], names[anchor]

    # -- depiction ---------------------------------------------------------------------------

    def _depict(self, T_goal: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        d = self.config.depiction
        angle = np.radians(rng.normal(0.0, d.rotation_sigma_deg)) if d.rotation_sigma_deg > 0 else 0.0
        R = rot_axis_angle(_random_axis(rng), float(angle))
        center_w = transform_points(T_goal, _center_o(self._target.asset)[None])[0]
        T = rotate_about(T_goal, R, center_w)
        T[:3, 3] += rng.normal(0.0, d.translation_sigma_m, size=3) if d.translation_sigma_m > 0 else 0.0
        scale = float(rng.uniform(d.scale_min, d.scale_max))
        return T, scale

    def _alter_anchor(self, rng: np.random.Generator) -> np.ndarray:
        """``T_alter``: a world-frame move of the anchor about its centre.

        A table-standing anchor slides horizontally and turns about world z; a
        wall-mounted one (the relation needs a wall at x < 0) slides within the
        wall plane (y, z) and turns about world x, so it never enters the wall.
        """
        f = self.config.faults
        shift = rng.uniform(*f.anchor_shift_m)
        phi = rng.uniform(0.0, 2 * np.pi)
        angle = np.radians(rng.uniform(*f.anchor_rotation_deg)) * rng.choice([-1.0, 1.0])
        if self.relation.needs_wall:
            axis, direction = np.array([1.0, 0.0, 0.0]), np.array([0.0, np.cos(phi), np.sin(phi)])
        else:
            axis, direction = np.array([0.0, 0.0, 1.0]), np.array([np.cos(phi), np.sin(phi), 0.0])
        center_w = transform_points(self._anchor.T_wo, _center_o(self._anchor.asset)[None])[0]
        T = rotate_about(np.eye(4), rot_axis_angle(axis, float(angle)), center_w)
        T[:3, 3] += shift * direction
        return T

    def _layout(self, target_asset: Asset, T_wo: np.ndarray, T_wa: np.ndarray) -> SceneLayout:
        objects = []
        for o in self.layout.objects:
            if o.name == self.target_name:
                objects.append(SceneObject(o.name, target_asset, np.array(T_wo, dtype=float), fixed=o.fixed))
            elif o.name == self.anchor_name:
                objects.append(SceneObject(o.name, o.asset, np.array(T_wa, dtype=float), fixed=o.fixed))
            else:
                objects.append(o)
        return dataclasses.replace(self.layout, objects=objects)

    def _compile(self, layout: SceneLayout, width: int, height: int):
        spec = build_spec(layout, offscreen=(max(width, 1200), max(height, 896)))
        return compile_scene(layout, spec)

    def _make_infeasible(self, sim, T_wo: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, str, float]:
        """Moves the depicted target so that it penetrates the anchor or floats; returns (T, kind, penetration)."""
        f = self.config.faults
        kind = f.infeasible_kind if f.infeasible_kind != "any" else str(rng.choice(["penetrate", "float", "unstable"]))
        name = self.target_name
        if kind == "unstable":
            # Tilted about a horizontal axis through its centre and raised until clear of the
            # scene: drawn as if it could stay there, it falls when simulated.
            tilt = np.radians(rng.uniform(*f.unstable_tilt_deg))
            phi = rng.uniform(0.0, 2 * np.pi)
            center_w = transform_points(T_wo, _center_o(self._target.asset)[None])[0]
            T0 = rotate_about(T_wo, rot_axis_angle(np.array([np.cos(phi), np.sin(phi), 0.0]), float(tilt)), center_w)
            T = T0.copy()
            for step in np.arange(0.0, _PENETRATE_MAX_TRAVEL, _PENETRATE_STEP):
                T[:3, 3] = T0[:3, 3] + np.array([0.0, 0.0, step])
                self._place(sim, T)
                if max_penetration(sim, name) <= 1e-3:
                    return T, kind, 0.0
            raise EditError("infeasible_goal (unstable): could not raise the tilted target clear of the scene")
        if kind == "float":
            lift = float(rng.uniform(*f.float_m))
            T = T_wo.copy()
            for _ in range(10):  # lift further if the raised pose still touches something
                T[:3, 3] = T_wo[:3, 3] + np.array([0.0, 0.0, lift])
                self._place(sim, T)
                if not touching(sim, name, tol=0.0):
                    return T, kind, 0.0
                lift += f.float_m[1]
            raise EditError("infeasible_goal (float): could not lift the target clear of the scene")
        depth = float(rng.uniform(*f.penetration_m))
        c_t = transform_points(T_wo, _center_o(self._target.asset)[None])[0]
        c_a = transform_points(self._anchor.T_wo, _center_o(self._anchor.asset)[None])[0]
        d = c_a - c_t
        if np.linalg.norm(d) < 1e-9:
            d = np.array([0.0, 0.0, -1.0])
        d = d / np.linalg.norm(d)
        T = T_wo.copy()
        for step in np.arange(0.0, _PENETRATE_MAX_TRAVEL, _PENETRATE_STEP):
            T[:3, 3] = T_wo[:3, 3] + step * d
            self._place(sim, T)
            pen = max_penetration(sim, name)
            if pen >= depth and self.anchor_name in touching(sim, name, tol=0.0):
                return T, kind, pen
        raise EditError("infeasible_goal (penetrate): the target never penetrated the anchor by the drawn depth")

    def _wrong_placement(self, sim, cam, rng: np.random.Generator) -> np.ndarray:
        """A plausible pose that is not the goal: upright on the table beside the anchor.

        Tries random directions around the anchor at a gap from its footprint; a placement
        must touch nothing but the table and lie inside the image. Falls back to the
        target's start position at a random yaw (the editor barely moved it).
        """
        f = self.config.faults
        target, name = self._target.asset, self.target_name
        verts = np.concatenate([h.vertices for h in target.collision]) if target.collision else target.mesh.vertices
        a_w = transform_points(self._anchor.T_wo, np.concatenate([h.vertices for h in self._anchor.asset.collision])
                               if self._anchor.asset.collision else self._anchor.asset.mesh.vertices)
        a_c = 0.5 * (a_w.min(axis=0) + a_w.max(axis=0))
        r_a = 0.5 * float(np.linalg.norm(a_w.max(axis=0)[:2] - a_w.min(axis=0)[:2]))

        def upright(yaw: float, xy: np.ndarray) -> np.ndarray:
            R = rot_axis_angle(np.array([0.0, 0.0, 1.0]), yaw) @ target.rest_rotation
            p = verts @ R.T
            c = 0.5 * (p.min(axis=0) + p.max(axis=0))
            return make_T(R, [xy[0] - c[0], xy[1] - c[1], 1e-4 - p[:, 2].min()])

        def fits(T: np.ndarray) -> bool:
            self._place(sim, T)
            if max_penetration(sim, name) > 1e-3 or touching(sim, name, tol=0.0) - {"table"}:
                return False
            uv, z = cam.project(transform_points(T, verts))
            m = _WRONG_MARGIN_PX
            return bool(np.all(z > 0) and np.all((uv[:, 0] >= m) & (uv[:, 0] < cam.width - m)
                                                 & (uv[:, 1] >= m) & (uv[:, 1] < cam.height - m)))

        r_t = 0.5 * float(np.linalg.norm(np.ptp(verts @ target.rest_rotation.T, axis=0)[:2]))
        for _ in range(_WRONG_TRIES):
            phi = rng.uniform(0.0, 2 * np.pi)
            if self.relation.needs_wall and np.cos(phi) < 0.3:  # the wall is behind the anchor (x < 0)
                continue
            dist = r_a + r_t + rng.uniform(*f.wrong_relation_gap_m)
            T = upright(rng.uniform(0.0, 2 * np.pi), a_c[:2] + dist * np.array([np.cos(phi), np.sin(phi)]))
            if fits(T):
                return T
        start = transform_points(self._target.T_wo, _center_o(target)[None])[0]
        for _ in range(_WRONG_TRIES):
            T = upright(rng.uniform(0.0, 2 * np.pi), start[:2])
            if fits(T):
                return T
        return np.array(self._target.T_wo, dtype=float)

    def _place(self, sim, T_wo: np.ndarray) -> None:
        if self._target.fixed:
            raise EditError(f"target '{self.target_name}' is fixed in the layout; it must be a free object")
        sim.set_object_pose(self.target_name, T_wo)
        mujoco.mj_forward(sim.model, sim.data)

    # -- the edit ----------------------------------------------------------------------------

    def edit(self, rendered: RenderedScene, prompt: str, rng: np.random.Generator) -> EditedImage:
        """Depicts a goal of the scene's relation as seen from ``rendered.camera``.

        Args:
            rendered: the render ``s0`` of ``layout`` (its camera and resolution are kept).
            prompt: the goal prompt (kept in the provenance; the goal comes from the relation).
            rng: the edit's only source of randomness.

        Returns:
            The edited image at the render's resolution; the record and sidecar are written to ``record_dir``.
        """
        cam = rendered.camera
        W, H = int(cam.width), int(cam.height)
        if np.asarray(rendered.rgb).shape[:2] != (H, W):
            raise EditError(f"rendered.rgb has shape {np.asarray(rendered.rgb).shape}, its camera says {W}x{H}")
        faults_cfg = self.config.faults
        T_wa = np.array(self._anchor.T_wo, dtype=float)

        # The faults come from a stream of their own: drawing them does not move ``rng``.
        frng = fault_stream(rng, self.fault_key)
        faults = draw_faults(faults_cfg, frng)
        fired = set(faults)

        T_goal = np.asarray(self.relation.sample_goal(self._target.asset, self._anchor.asset, T_wa, rng), dtype=float)
        if T_goal.shape != (4, 4):
            raise EditError(f"relation '{self.relation.name}' returned a goal of shape {T_goal.shape}, expected (4, 4)")
        T_dep, scale = self._depict(T_goal, rng)
        T_wa_dep = T_wa
        if "anchor_altered" in fired:
            T_alter = self._alter_anchor(frng)
            T_wa_dep = T_alter @ T_wa
            T_dep = T_alter @ T_dep  # the editor draws the target in relation to the anchor it drew

        target_asset = scaled_asset(self._target.asset, scale)
        sim = self._compile(self._layout(target_asset, T_dep, T_wa_dep), W, H)
        if "wrong_relation" in fired:
            T_dep = self._wrong_placement(sim, cam, frng)
        infeasible = ""
        if "infeasible_goal" in fired:
            T_dep, infeasible, _ = self._make_infeasible(sim, T_dep, frng)
        self._place(sim, T_dep)
        penetration = max_penetration(sim, self.target_name)
        touches = sorted(touching(sim, self.target_name))

        with SceneRenderer(sim) as r:
            view = r.render(cam)
        image, depth, seg = view.rgb, view.depth, view.seg
        target_mask = seg == view.object_ids[self.target_name]

        shift = np.zeros(2)
        if "image_shift" in fired:
            length = frng.uniform(*faults_cfg.image_shift_px)
            phi = frng.uniform(0.0, 2 * np.pi)
            shift = np.rint(length * np.array([np.cos(phi), np.sin(phi)]))
            image = shift_image(image, shift[0], shift[1], cv2.BORDER_REPLICATE)
            depth = shift_image(depth, shift[0], shift[1], cv2.BORDER_REPLICATE)
            target_mask = shift_image(target_mask.astype(np.uint8), shift[0], shift[1], cv2.BORDER_CONSTANT) > 0

        photo: dict = {}
        if self.config.photometric.enabled:
            image, params = photometric.corrupt(image, rng, **self.config.photometric.ranges())
            photo = params.to_dict()

        record = EvaluationRecord(
            task="goal",
            relation=self.relation.name,
            T_wo_goal=T_goal,
            T_wo_depicted=T_dep,
            scale=scale,
            T_wa=T_wa,
            T_wa_depicted=T_wa_dep,
            target_mask=target_mask,
            image_shift_px=shift,
            faults=tuple(faults),
            infeasible=infeasible,
            goal_penetration_m=penetration,
            photometric=photo,
            extra={"touching": touches, "target_pixels": int(target_mask.sum())},
        )
        write_record(self.record_dir, record)
        sidecar = {SIDECAR_DEPTH_KEY: np.ascontiguousarray(depth, dtype=np.float32)}
        write_sidecar(self.record_dir, sidecar)
        provenance = {
            "backend": self.name,
            "prompt": prompt,
            "resized": False,
            "returned_size": [W, H],
        }
        return EditedImage(image=np.ascontiguousarray(image), provenance=provenance, sidecar=sidecar)
