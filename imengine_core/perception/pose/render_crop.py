"""The target rendered alone in a crop of the goal camera, with the observation resampled to that crop.

The crop is the target mask's bounding box grown by a margin; it is rendered at a chosen
resolution and, optionally, in a tighter window round the mask (``set_resolution``). Renders
are kept by pose (``_view``), so a search that revisits a pose does not render it again.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import TYPE_CHECKING, Any, Self

import cv2
import mujoco
import numpy as np

from ...assets.asset import Asset
from ...geometry.camera import Camera
from ...geometry.se3 import transform_points
from ...sim.render import SceneRenderer
from ...sim.scene import SceneLayout, SceneObject, build_spec, compile_scene

if TYPE_CHECKING:
    from .render_score import RenderScore


class CropRenderer:
    """Renders the target alone in a crop of the goal camera; holds the observation and the score's settings.

    Args:
        asset: the target asset.
        camera: the goal view.
        image: ``(H, W, 3) uint8`` edited image.
        mask: ``(H, W)`` bool observed target mask.
        depth: ``(H, W)`` aligned goal depth [m].
        scene_depth: ``(H, W)`` z-depth [m] of the original render (occluders), or ``None``.
        pad: crop margin round the mask bounding box, as a fraction of its larger side.
        depth_tolerance: depth agreement threshold [m].
        occlusion_tolerance: margin [m] of the occlusion test against ``scene_depth``.
        appearance_weight: weight of the appearance cue in ``total``.
        max_side: crops larger than this [px] are rendered scaled down to it.
        scene_rgb: ``(H, W, 3) uint8`` original render ``s0`` (the background the target is
            composited over), or ``None`` (no composite cue).
        composite_weight: weight of the composite cue in ``total``.
        floor_z: world height [m] of the table top, which the target cannot be below (``None``: no table).
        composite_cap: per-pixel colour difference [0-255 units, sum of channels] at which the
            composite cost saturates (robust to shadows and specular highlights).
        depth_smoothing_px: width [full-resolution px] over which the predicted depth is smoothed
            across depth discontinuities (``expected_depth``); 0 compares the rendered depth itself.
    """

    view_cache_size = 32  # renders kept by pose (a few MB at the final resolution)
    # Full-resolution bounds of the compared window [px]: fractional once ``set_resolution``
    # narrows it to a block of the resampled crop.
    y0: float
    y1: float
    x0: float
    x1: float

    def __init__(self, asset: Asset, camera: Camera, image: np.ndarray, mask: np.ndarray, depth: np.ndarray,
                 scene_depth: np.ndarray | None = None, pad: float = 0.6, depth_tolerance: float = 0.01,
                 occlusion_tolerance: float = 0.01, appearance_weight: float = 1.0, max_side: int = 320,
                 scene_rgb: np.ndarray | None = None, composite_weight: float = 2.0, composite_cap: float = 90.0,
                 floor_z: float | None = 0.0, depth_smoothing_px: float = 0.0):
        H, W = mask.shape
        ys, xs = np.nonzero(mask)
        side = max(ys.max() - ys.min(), xs.max() - xs.min()) + 1
        self._mask_box = (int(ys.min()), int(ys.max()), int(xs.min()), int(xs.max()), int(side), H, W)
        self._crop = self._window(pad)
        self.y0, self.y1, self.x0, self.x1 = self._crop
        self._full_camera = camera
        self._inputs: dict[str, Any] = dict(
            image=np.asarray(image), mask=np.asarray(mask, bool), depth=np.asarray(depth, np.float32),
            scene_depth=None if scene_depth is None else np.asarray(scene_depth, np.float32),
            scene_rgb=None if scene_rgb is None else np.asarray(scene_rgb))
        self.composite_weight = composite_weight
        self.composite_cap = composite_cap
        self.depth_tolerance = depth_tolerance
        self.depth_smoothing_px = float(depth_smoothing_px)
        self.occlusion_tolerance = occlusion_tolerance
        self.appearance_weight = appearance_weight
        self.gain = None
        if scene_rgb is not None:
            from ..segmentation import photometric_gain

            # The edit's global colour change (exposure, cast) is undone on the observation.
            self.gain = photometric_gain(self._inputs["image"], self._inputs["scene_rgb"],
                                         ignore=self._inputs["mask"]).astype(np.float32)
            # Transparent targets (glass) let the scene through; how much is fitted per
            # hypothesis (``composite``), starting from two layers of the most transparent part.
            alpha = min(float(p.rgba[3]) for p in asset.visual)
            self.transmission = (1.0 - alpha) ** 2 if alpha < 0.999 else 0.0
        w0, h0 = self.x1 - self.x0, self.y1 - self.y0
        s_max = min(1.0, max_side / max(w0, h0))  # the largest render: the whole crop at ``max_side``
        layout = SceneLayout(objects=[SceneObject("target", asset, np.eye(4))], table=None)
        spec = build_spec(layout, offscreen=(max(int(round(w0 * s_max)), 8), max(int(round(h0 * s_max)), 8)))
        spec.visual.quality.shadowsize = 256
        self.sim = compile_scene(layout, spec)
        self.renderer = SceneRenderer(self.sim)
        self.tid = self.sim.object_ids["target"]
        self._qadr = int(self.sim.model.jnt_qposadr[self.sim.model.body_jntadr[self.sim.body_id("target")]])
        self._quat = np.zeros(4)
        self._pts = asset.sample_surface(600, seed=0)
        self.floor_z = floor_z
        # Renders and scores by pose: the searches revisit poses (a sweep that found nothing
        # repeats the previous sweep's moves, a ray scan's zero offset is its start). Keys are
        # the exact pose bytes, so a hit returns what rendering that pose again would.
        # ``(rgb, depth, mask)``; ``rgb`` is ``None`` for a geometry-only render.
        self._views: OrderedDict[bytes, tuple[np.ndarray | None, np.ndarray, np.ndarray]] = OrderedDict()
        self._scores_by_key: dict[tuple, RenderScore] = {}  # by ``RenderScorer._score_key``
        self.renders = 0  # colour renders
        self.geometry_renders = 0  # depth and segmentation only
        self.set_resolution(max_side)

    def _window(self, pad: float) -> tuple[int, int, int, int]:
        """``(y0, y1, x0, x1)`` [full-resolution px]: the mask's bounding box grown by ``pad`` of its
        larger side + 8 px."""
        r0, r1, c0, c1, side, H, W = self._mask_box
        p = int(np.ceil(pad * side)) + 8
        return max(r0 - p, 0), min(r1 + p + 1, H), max(c0 - p, 0), min(c1 + p + 1, W)

    def set_resolution(self, max_side: int, blur: float = 1.0, pad: float | None = None) -> None:
        """Renders and compares at most ``max_side`` [px] per crop side from now on (at most the
        constructor's ``max_side``): a coarse search can run at a low resolution, the final
        refinement at a higher one, with one GL context.

        Args:
            max_side: side [px] of the constructor's crop at this resolution.
            blur: Gaussian sigma [crop px] of the composite comparison (and, above 1, of the
                grey levels of the NCC).
            pad: margin of a tighter window round the mask (fraction of its larger side, as the
                constructor's ``pad``); ``None``: the whole crop. The window is a block of the
                crop's pixels (the same resampled observation, the camera's principal point
                shifted by whole pixels), so a pose that stays inside it scores as on the whole
                crop (colours may differ by the rasteriser's rounding, a few levels on a few
                pixels), from fewer pixels; what falls outside counts as in ``outside_fraction``.
        """
        self._views.clear()
        self.y0, self.y1, self.x0, self.x1 = self._crop
        w0, h0 = self.x1 - self.x0, self.y1 - self.y0
        # Large crops are rendered and compared at a reduced scale (cost grows with the pixel count).
        self.scale = min(1.0, max_side / max(w0, h0))
        w = min(max(int(round(w0 * self.scale)), 8), self.renderer.max_width)
        h = min(max(int(round(h0 * self.scale)), 8), self.renderer.max_height)
        K = np.asarray(self._full_camera.K, float).copy()
        K[0, 2] -= self.x0
        K[1, 2] -= self.y0
        K[:2] *= np.array([[w / w0], [h / h0]])
        K[1, 1] = K[0, 0]  # square pixels (w / w0 and h / h0 differ by rounding only)
        sl = (slice(self.y0, self.y1), slice(self.x0, self.x1))
        # The window [crop px]: the whole crop, or the block of it round the mask.
        wy0, wy1, wx0, wx1 = 0, h, 0, w
        if pad is not None:
            y0, y1, x0, x1 = self._window(pad)
            sx, sy = w / w0, h / h0
            wy0, wy1 = max(int(np.floor((y0 - self.y0) * sy)), 0), min(int(np.ceil((y1 - self.y0) * sy)), h)
            wx0, wx1 = max(int(np.floor((x0 - self.x0) * sx)), 0), min(int(np.ceil((x1 - self.x0) * sx)), w)
            K[0, 2] -= wx0
            K[1, 2] -= wy0
            # Full-resolution bounds of the window (``outside_fraction``).
            self.y0, self.y1 = self.y0 + wy0 / sy, self.y0 + wy1 / sy
            self.x0, self.x1 = self.x0 + wx0 / sx, self.x0 + wx1 / sx
        win = (slice(wy0, wy1), slice(wx0, wx1))
        self.camera = Camera(K=K, T_cw=self._full_camera.T_cw, width=wx1 - wx0, height=wy1 - wy0)

        def crop(a: np.ndarray, interp: int) -> np.ndarray:
            a = np.ascontiguousarray(a[sl])
            return a if (w, h) == (w0, h0) else cv2.resize(a, (w, h), interpolation=interp)

        inp = self._inputs
        self.blur = float(blur)
        self.mask = np.ascontiguousarray(crop(inp["mask"].astype(np.uint8), cv2.INTER_NEAREST).astype(bool)[win])
        self.depth = np.ascontiguousarray(crop(inp["depth"], cv2.INTER_NEAREST).astype(float)[win])
        self.scene_depth = None if inp["scene_depth"] is None else np.ascontiguousarray(
            crop(inp["scene_depth"], cv2.INTER_NEAREST).astype(float)[win])
        self.gray = np.ascontiguousarray(self._blur_gray(crop(cv2.cvtColor(np.ascontiguousarray(inp["image"]),
                                                                          cv2.COLOR_RGB2GRAY),
                                                              cv2.INTER_AREA).astype(np.float32))[win])
        self.bg = None
        self._backdrop = None
        if inp["scene_rgb"] is not None:
            assert self.gain is not None  # fitted in the constructor with ``scene_rgb``
            obs = crop(inp["image"], cv2.INTER_AREA).astype(np.float32) / self.gain[None, None]
            self.obs_rgb = np.ascontiguousarray(cv2.GaussianBlur(obs, (0, 0), self.blur)[win])
            self.bg = np.ascontiguousarray(crop(inp["scene_rgb"], cv2.INTER_AREA).astype(np.float32)[win])
            self.bg_cost = np.minimum(np.abs(self.bg - self.obs_rgb).sum(axis=2), self.composite_cap)
            # The studio background behind a transparent target in the template render.
            far = np.eye(4)
            far[:3, 3] = self.camera.T_wc[:3, 3] - 100.0 * self.camera.T_wc[:3, 2]
            sky = self._render_rgb(far)[0]
            self.sky = sky.astype(np.float32)
            # An opaque target's renders are laid over that background by their coverage instead of
            # drawing the skybox again (the same colours at less cost: SceneRenderer.render).
            self._backdrop = sky if self.transmission == 0 else None

    def _blur_gray(self, g: np.ndarray) -> np.ndarray:
        # Grey levels for the NCC: sharp at the default blur (1 px), low-passed like the composite above it.
        return cv2.GaussianBlur(g, (0, 0), self.blur) if self.blur > 1.0 else g

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _render_rgb(self, T_wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rgb, depth, mask)`` of the crop at ``T_wo`` (read-only: they may be shared with later calls)."""
        return self._view(T_wo, colour=True)

    def _render_geometry(self, T_wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(depth, mask)`` of the crop at ``T_wo``, without the colour pass when no cached render has it."""
        return self._view(T_wo, colour=False)[1:]

    def _view(self, T_wo: np.ndarray, colour: bool) -> tuple:
        key = np.ascontiguousarray(T_wo, dtype=float).tobytes()
        hit = self._views.get(key)
        if hit is not None and (hit[0] is not None or not colour):
            self._views.move_to_end(key)
            return hit
        # The target's free joint set directly, with MuJoCo's own rotation-to-quaternion (cheaper than
        # SimScene.set_object_pose's name lookup and SciPy conversion, once per render).
        T_wo = np.asarray(T_wo, float)
        qpos = self.sim.data.qpos
        qpos[self._qadr:self._qadr + 3] = T_wo[:3, 3]
        mujoco.mju_mat2Quat(self._quat, np.ascontiguousarray(T_wo[:3, :3]).ravel())
        qpos[self._qadr + 3:self._qadr + 7] = self._quat
        mujoco.mj_forward(self.sim.model, self.sim.data)
        out: tuple[np.ndarray | None, np.ndarray, np.ndarray]
        if colour:
            v = self.renderer.render(self.camera, background=self._backdrop)
            out = (v.rgb, v.depth, v.seg == self.tid)
            self.renders += 1
        else:
            d, seg = self.renderer.render_geometry(self.camera)
            out = (None, d, seg == self.tid)
            self.geometry_renders += 1
        for a in out[1:] if out[0] is None else out:
            a.setflags(write=False)
        self._views[key] = out
        self._views.move_to_end(key)
        if len(self._views) > self.view_cache_size:
            self._views.popitem(last=False)
        return out

    def render(self, T_wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(gray (h, w) float32, depth (h, w) [m], mask (h, w) bool)`` of the target at ``T_wo`` in the crop."""
        rgb, d, m = self._render_rgb(T_wo)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32), d, m

    def seen_mask(self, d_r: np.ndarray, m_r: np.ndarray, tolerance: float | None = None) -> np.ndarray:
        """``(h, w)`` bool: rendered target pixels in front of the static scene (all of ``m_r``
        without ``scene_depth``)."""
        if self.scene_depth is None:
            return m_r
        tol = self.occlusion_tolerance if tolerance is None else tolerance
        return m_r & ((self.scene_depth <= 0) | (d_r < self.scene_depth - tol))

    def below_floor_fraction(self, T_wo: np.ndarray) -> float:
        """Fraction of the object's surface samples below the table top (``floor_z`` minus 5 mm).

        Behind the table top the occlusion-aware silhouette cannot see a pose's error, but
        the target cannot be inside the table.
        """
        if self.floor_z is None:
            return 0.0
        z = transform_points(np.asarray(T_wo, float), self._pts)[:, 2]
        return float((z < self.floor_z - 0.005).mean())

    def outside_fraction(self, T_wo: np.ndarray) -> float:
        """Fraction of the object's surface samples that fall outside the crop where they would be seen.

        The crop bounds what the silhouette compares; a pose that puts part of the object
        beyond it (a bottle turned to stick out of its rack cell) is charged for that part here:
        a sample outside the crop counts unless the full image's static scene hides it.
        """
        cam = self._full_camera
        pc = transform_points(cam.T_cw @ np.asarray(T_wo, float), self._pts)
        z = np.maximum(pc[:, 2], 1e-6)
        u = cam.K[0, 0] * pc[:, 0] / z + cam.K[0, 2]
        v = cam.K[1, 1] * pc[:, 1] / z + cam.K[1, 2]
        out = ~((u >= self.x0) & (u < self.x1) & (v >= self.y0) & (v < self.y1))
        if not out.any():
            return 0.0
        sd = self._inputs["scene_depth"]
        if sd is not None:
            H, W = sd.shape
            iu, iv = np.clip(u[out].astype(int), 0, W - 1), np.clip(v[out].astype(int), 0, H - 1)
            in_img = (u[out] >= 0) & (u[out] < W) & (v[out] >= 0) & (v[out] < H)
            d = sd[iv, iu]
            hidden = in_img & (d > 0) & (pc[out, 2] > d + self.occlusion_tolerance)
            return float((~hidden).sum() / len(self._pts))
        return float(out.mean())
