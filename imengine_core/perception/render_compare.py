"""Render-and-compare scoring of goal-pose hypotheses.

A hypothesis ``T_wo`` is rendered (MuJoCo, the target alone, the goal camera cropped
round the target mask) and compared with the observation on three cues:

* silhouette: IoU of the rendered mask with the observed mask, occlusion-aware: a
  rendered pixel outside the observed mask only counts against the pose where the
  rendered surface lies in front of the static scene (behind the anchor the target may
  be hidden);
* depth: fraction of the overlap whose predicted depth agrees with the aligned depth; the
  prediction is the rendered depth, or (``depth_smoothing_px`` > 0) the rendered target laid
  over the static scene's depth and smoothed across the discontinuities as a monocular depth
  model smooths them (a thin wire then reads partly as the wall behind it);
* appearance: zero-mean normalised cross-correlation of the grey levels on the overlap
  (texture tells apart poses that the geometry cannot, e.g. an object flipped about a
  geometric symmetry that its texture or a handle breaks);
* composite (when the original render ``s0`` is given): the hypothesis rendered *into the
  scene* — the target's render laid over ``s0`` where it lies in front of the static scene,
  seen through by its transparency — against the edited image (corrected for the edit's
  global colour gain), over the union of both silhouettes. It scores the fraction of the
  edit's change from ``s0`` that the hypothesis explains, so small distinctive parts (a
  mug's handle, a tube's rim against its round bottom, seen through the glass) count at
  their true colours against the true background.

It also refines the translation of a hypothesis along the viewing ray and in the image
plane to the silhouette, which the depth of thin objects (edge bleeding) biases; centres
coarse hypotheses on the observed mask in the image plane (``centre_on_mask``); and fits the
distance to the depth over a small range of drawn sizes (``fit_scale``): silhouette and
texture fix only the ratio of the target's size to its distance.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from ..assets.asset import Asset
from ..geometry.camera import Camera
from ..geometry.se3 import transform_points
from ..sim.render import SceneRenderer
from ..sim.scene import SceneLayout, SceneObject, build_spec, compile_scene


@dataclass(frozen=True)
class RenderScore:
    """Cues of one hypothesis (all in [0, 1] but ``appearance`` in [-1, 1]).

    Attributes:
        silhouette: occlusion-aware silhouette IoU.
        depth: fraction of overlap pixels with rendered depth within tolerance of the goal depth.
        appearance: grey-level NCC on the overlap.
        total: combined score (higher is better).
    """

    silhouette: float
    depth: float
    appearance: float
    total: float
    composite: float = 0.0


class HypothesisRenderer:
    """Renders the target alone in a crop of the goal camera and scores poses against the observation.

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
        self._inputs = dict(image=np.asarray(image), mask=np.asarray(mask, bool), depth=np.asarray(depth, np.float32),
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
            from .segmentation import photometric_gain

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
        self._views: OrderedDict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()
        self._scores_by_key: dict[tuple, RenderScore] = {}
        # Scores poses at once (``_sweep``; e.g. in several processes); ``None``: one by one with ``score``.
        self.score_many = None
        self.renders = 0  # colour renders
        self.geometry_renders = 0  # depth and segmentation only
        self.set_resolution(max_side)

    def _window(self, pad: float) -> tuple[int, int, int, int]:
        """``(y0, y1, x0, x1)`` [full-resolution px]: the mask's bounding box grown by ``pad`` of its larger side + 8 px."""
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

    def __enter__(self) -> "HypothesisRenderer":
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
        # The target's free joint set directly (MuJoCo's own rotation-to-quaternion: SimScene.set_object_pose's
        # name lookup and SciPy conversion cost a third of a millisecond per render).
        T_wo = np.asarray(T_wo, float)
        qpos = self.sim.data.qpos
        qpos[self._qadr:self._qadr + 3] = T_wo[:3, 3]
        mujoco.mju_mat2Quat(self._quat, np.ascontiguousarray(T_wo[:3, :3]).ravel())
        qpos[self._qadr + 3:self._qadr + 7] = self._quat
        mujoco.mj_forward(self.sim.model, self.sim.data)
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

    def _score_key(self, T_wo: np.ndarray) -> tuple:
        return (np.ascontiguousarray(T_wo, dtype=float).tobytes(), self.scale, self.blur, self.depth_tolerance,
                self.occlusion_tolerance, self.appearance_weight, self.composite_weight, self.composite_cap,
                self.depth_smoothing_px, self.floor_z, self.camera.width, self.camera.height, self.x0, self.y0)

    def render(self, T_wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(gray (h, w) float32, depth (h, w) [m], mask (h, w) bool)`` of the target at ``T_wo`` in the crop."""
        rgb, d, m = self._render_rgb(T_wo)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32), d, m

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

    def composite(self, rgb: np.ndarray, seen: np.ndarray,
                  window: tuple[slice, slice] = (slice(None), slice(None))) -> np.ndarray:
        """``(h, w, 3) float32``: the rendered target laid over ``s0`` where it is ``seen`` (in front of the scene).

        ``rgb`` and ``seen`` may be a ``window`` of the crop (``(rows, cols)`` slices); the
        composite is then of that window.
        """
        r = rgb.astype(np.float32)
        bg = self.bg[window]
        if self.transmission > 0 and seen.any():
            # How much of the scene shows through: least squares on the seen pixels, within [0, 1].
            sky = self.sky[window]
            dv = (bg - sky)[seen]
            res = (self.obs_rgb[window] - r)[seen]
            den = float((dv * dv).sum())
            tr = float(np.clip((dv * res).sum() / den, 0.0, 1.0)) if den > 1e-6 else self.transmission
            r = r + tr * (bg - sky)
        c = np.where(seen[..., None], r, bg)
        return cv2.GaussianBlur(c, (0, 0), self.blur)

    def composite_score(self, rgb: np.ndarray, seen: np.ndarray) -> float:
        """Fraction of the edit's change from ``s0`` (robust colour cost) that the composite explains, in [-1, 1]."""
        region = cv2.dilate((seen | self.mask).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        base = float(self.bg_cost[region].sum())
        if base <= 1e-6:
            return 0.0
        # Only the region's bounding box and the blur's reach round it enter the cost: the same
        # numbers as over the whole crop, from fewer pixels.
        win = _bbox_window(region, int(np.ceil(4.0 * self.blur)) + 1)
        comp = self.composite(rgb[win], seen[win], win)
        cost = np.minimum(np.abs(comp - self.obs_rgb[win]).sum(axis=2), self.composite_cap)
        return float(np.clip(1.0 - cost[region[win]].sum() / base, -1.0, 1.0))

    def score(self, T_wo: np.ndarray) -> RenderScore:
        """Silhouette, depth, appearance (and composite) agreement of the pose ``T_wo``."""
        key = self._score_key(T_wo)
        hit = self._scores_by_key.get(key)
        if hit is None:
            hit = self._scores_by_key[key] = self._score(T_wo)
        return hit

    def _score(self, T_wo: np.ndarray) -> RenderScore:
        rgb, d_r, m_r = self._render_rgb(T_wo)
        g_r = self._blur_gray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32))
        m_o = self.mask
        if self.scene_depth is None:
            seen = m_r
        else:
            sd = self.scene_depth
            seen = m_r & ((sd <= 0) | (d_r < sd - self.occlusion_tolerance))
        inter = m_r & m_o
        union = int(m_o.sum()) + int((seen & ~m_o).sum())
        sil = float(inter.sum() / union) if union else 0.0
        sil *= max(1.0 - self.outside_fraction(T_wo) - self.below_floor_fraction(T_wo), 0.0)
        ov = inter & (self.depth > 0)
        d_m = self.expected_depth(d_r, seen)
        dep = float((np.abs(d_m[ov] - self.depth[ov]) < self.depth_tolerance).mean()) if ov.sum() > 10 else 0.0
        app = _ncc(g_r[inter], self.gray[inter]) if inter.sum() > 20 else 0.0
        total = sil * (0.5 + 0.5 * dep) * (1.0 + self.appearance_weight * max(app, 0.0))
        comp = 0.0
        if self.bg is not None:
            # In front of the static scene (no tolerance: a target resting on a surface is seen).
            front = m_r if self.scene_depth is None else m_r & ((self.scene_depth <= 0) | (d_r < self.scene_depth + 0.002))
            comp = self.composite_score(rgb, front)
            total *= 1.0 + self.composite_weight * max(comp, 0.0)
        return RenderScore(sil, dep, app, float(total), comp)

    def expected_depth(self, d_r: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """``(h, w)`` depth [m] the monocular estimate should show with the target at the rendered pose.

        With ``depth_smoothing_px`` > 0 (and ``scene_depth`` given) the rendered target is laid over the
        static scene's depth and smoothed across the depth discontinuities over that many full-resolution
        pixels, as monocular networks do: a 2-3 px wire in front of a wall then reads partly as the wall,
        so its observed depth is compared with what the pose predicts there, not with its own surface.
        """
        if self.depth_smoothing_px <= 0 or self.scene_depth is None:
            return d_r
        r = self.depth_smoothing_px * self.scale
        n = max(int(round(r)), 1)
        sigma = max(r / 1.5, 0.5)
        # Computed on the rendered silhouette's bounding box and the filters' reach round it
        # (the band, the blur): exact there; elsewhere the rendered depth (0) is returned.
        win = _bbox_window(d_r > 0, max(n + 2, int(np.ceil(4.0 * sigma)) + 1))
        d_w = d_r[win]
        sd = self.scene_depth[win]
        comp = np.where(seen[win], d_w, np.where(sd > 0, sd, d_w)).astype(np.float32)
        k3 = np.ones((3, 3), np.uint8)
        edges = (cv2.dilate(comp, k3) - cv2.erode(comp, k3)) > 2.0 * self.depth_tolerance
        band = cv2.dilate(edges.astype(np.uint8), np.ones((2 * n + 1,) * 2, np.uint8)).astype(bool)
        blurred = cv2.GaussianBlur(comp, (0, 0), sigma)
        out = np.array(d_r, copy=True)
        out[win] = np.where(band, blurred, d_w)
        return out

    def fit_scale(self, T_wo: np.ndarray, scales: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Rescales the pose along the view to the size the depth shows; the image stays the same.

        An edit may draw the target a few percent larger or smaller than the mesh. The target
        scaled by ``s`` about its origin with its camera-frame translation scaled by ``s`` projects
        to the same image (silhouette, texture) with depths times ``s``: silhouette and texture fit
        only the ratio of size to distance, the depth fixes the distance. Of ``scales`` the one
        whose scaled depth (``expected_depth``) has the least truncated mean absolute difference
        (``depth_tolerance``) from the goal depth on the overlap pixels is kept.

        Args:
            T_wo: ``(4, 4)`` pose of the unscaled mesh (the silhouette and texture fit).
            scales: ``(S,)`` candidate scales [-].

        Returns:
            ``(T_wo (4, 4) with the camera-frame translation times s, s, depth agreement at s)``.
        """
        T = np.asarray(T_wo, float)
        d_r, m_r = self._render_geometry(T)
        seen = self.seen_mask(d_r, m_r)
        ov = m_r & self.mask & (self.depth > 0)
        if ov.sum() <= 10:
            return T.copy(), 1.0, 0.0
        scales = np.asarray(scales, float)
        res = [np.abs(self.expected_depth(s * d_r, seen)[ov] - self.depth[ov]) for s in scales]
        cost = np.array([np.minimum(r, self.depth_tolerance).mean() for r in res])
        k = int(np.argmin(cost))
        T_co = self.camera.T_cw @ T
        T_co[:3, 3] *= scales[k]
        return self.camera.T_wc @ T_co, float(scales[k]), float((res[k] < self.depth_tolerance).mean())

    def seen_mask(self, d_r: np.ndarray, m_r: np.ndarray, tolerance: float | None = None) -> np.ndarray:
        """``(h, w)`` bool: rendered target pixels in front of the static scene (all of ``m_r`` without ``scene_depth``)."""
        if self.scene_depth is None:
            return m_r
        tol = self.occlusion_tolerance if tolerance is None else tolerance
        return m_r & ((self.scene_depth <= 0) | (d_r < self.scene_depth - tol))

    def centre_on_mask(self, T_wo: np.ndarray, iterations: int = 1) -> np.ndarray:
        """Shifts ``T_wo`` parallel to the image plane so that its seen silhouette's centroid falls on the observed mask's.

        A coarse hypothesis centred on the goal cloud in 3D inherits the cloud's bias (depth
        bleeding at the silhouette of thin parts); the texture and silhouette cues are so
        sharp that a few millimetres hide a right rotation behind wrong ones. Centring in the
        image, where they are compared, lets coarse rotations be ranked on their shape.

        Args:
            T_wo: ``(4, 4)`` pose.
            iterations: render-and-shift rounds.

        Returns:
            ``(4, 4)`` the shifted pose (the input when less than 5 rendered pixels are seen).
        """
        T = np.asarray(T_wo, float).copy()
        ys_o, xs_o = np.nonzero(self.mask)
        if not len(ys_o):
            return T
        for _ in range(iterations):
            d_r, m_r = self._render_geometry(T)
            ys, xs = np.nonzero(self.seen_mask(d_r, m_r))
            if len(ys) < 5:
                break
            T[:3, 3] += self._image_shift(T, xs_o.mean() - xs.mean(), ys_o.mean() - ys.mean())
        return T

    def _image_shift(self, T_wo: np.ndarray, dx: float, dy: float) -> np.ndarray:
        """World translation [m] that moves ``T_wo``'s origin by ``(dx, dy)`` crop pixels at its depth."""
        z = float((self.camera.T_cw @ np.append(T_wo[:3, 3], 1.0))[2])  # depth of the origin [m]
        px = z / float(self.camera.K[0, 0])  # metres per crop pixel at that depth
        R_wc = self.camera.T_wc[:3, :3]
        return px * (dx * R_wc[:, 0] + dy * R_wc[:, 1])

    def centred_silhouette(self, T_wo: np.ndarray) -> tuple[np.ndarray, float]:
        """``centre_on_mask`` (one round) and an estimate of the centred pose's silhouette cue, from one depth render.

        The seen silhouette at ``T_wo`` moved by the centring shift (whole crop pixels) stands in for
        the centred pose's: its occlusion-aware IoU with the observed mask, times the part of the
        object inside the crop and above the table (as in ``score``). A cheap cue to rank many coarse
        poses by before their colours are rendered.

        Returns:
            ``(T_wo (4, 4) centred, silhouette estimate in [0, 1])`` (the input and 0 when less than 5 pixels are seen).
        """
        T = np.asarray(T_wo, float).copy()
        d_r, m_r = self._render_geometry(T)
        seen = self.seen_mask(d_r, m_r)
        ys, xs = np.nonzero(seen)
        ys_o, xs_o = np.nonzero(self.mask)
        if len(ys) < 5 or not len(ys_o):
            return T, 0.0
        dx, dy = xs_o.mean() - xs.mean(), ys_o.mean() - ys.mean()
        T[:3, 3] += self._image_shift(T, dx, dy)
        h, w = seen.shape
        ys, xs = ys + int(round(dy)), xs + int(round(dx))
        ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
        on = self.mask[ys[ok], xs[ok]]
        inter = int(on.sum())
        union = int(self.mask.sum()) + int((~on).sum())
        sil = inter / union if union else 0.0
        return T, sil * max(1.0 - self.outside_fraction(T) - self.below_floor_fraction(T), 0.0)

    def refine_translation(self, T_wo: np.ndarray, ray_range: float = 0.05, ray_steps: int = 11,
                           rounds: int = 2, max_sweeps: int = 4) -> tuple[np.ndarray, RenderScore]:
        """Moves ``T_wo`` along the viewing ray and in the image plane to maximise the score.

        A coordinate search: ``ray_steps`` offsets along the ray through the object origin
        within ``±ray_range`` [m], then image-plane shifts of 2 and 1 full-resolution pixels;
        each round the ray span shrinks threefold and the shifts halve. The rotation is kept.
        Each shift size sweeps at most ``max_sweeps`` times.

        Returns:
            ``(T_wo (4, 4), RenderScore)`` of the best pose found (the input if nothing beats it).
        """
        T_best = np.asarray(T_wo, float).copy()
        s_best = self.score(T_best)
        R_wc = self.camera.T_wc[:3, :3]
        cam_pos = self.camera.T_wc[:3, 3]
        f = float(self.camera.K[0, 0])
        for k in range(rounds):
            ray = T_best[:3, 3] - cam_pos
            dist = float(np.linalg.norm(ray))
            ray /= dist
            span = ray_range / (3.0 ** k)
            T_ray, s_ray = T_best, s_best
            scan = []
            for s in np.linspace(-span, span, ray_steps):
                T = T_best.copy()
                T[:3, 3] = T_best[:3, 3] + s * ray
                scan.append(T)
            for T, sc in zip(scan, self._scores(scan)):
                if sc.total > s_ray.total + 1e-6:
                    T_ray, s_ray = T, sc
            T_best, s_best = T_ray, s_ray
            px = dist / (f / self.scale)  # metres per full-resolution pixel at the object
            for step in (2.0 * px / (2 ** k), 1.0 * px / (2 ** k)):
                def shifted(T: np.ndarray, move: tuple[int, float], step=step) -> np.ndarray:
                    axis, sign = move
                    T = T.copy()
                    T[:3, 3] += sign * step * R_wc[:, axis]
                    return T

                moves = [(axis, sign) for axis in (0, 1) for sign in (-1.0, 1.0)]
                improved, sweeps, back = True, 0, None
                while improved and sweeps < max_sweeps:
                    sweeps += 1
                    T_best, s_best, improved, back = self._sweep(T_best, s_best, moves, back, shifted)
        return T_best, s_best


    def refine_rotation(self, T_wo: np.ndarray, centre_o: np.ndarray, axes_o: np.ndarray,
                        steps_deg: tuple[float, ...] = (8.0, 4.0, 2.0, 1.0),
                        max_sweeps: int = 3) -> tuple[np.ndarray, RenderScore]:
        """Coordinate search over small turns about ``axes_o`` through ``centre_o`` (``(3, K)`` columns, object frame).

        Texture fixes the turn about an axis of geometric symmetry, which the depth fit leaves free.
        Each step [deg] sweeps all axes and signs until nothing improves, at most ``max_sweeps``
        times (a longer drift is left to the next, finer step).

        Returns:
            ``(T_wo (4, 4), RenderScore)`` of the best pose found.
        """
        from scipy.spatial.transform import Rotation

        T_best = np.asarray(T_wo, float).copy()
        s_best = self.score(T_best)
        for step in steps_deg:
            def turned(T: np.ndarray, move: tuple[int, float], step=step) -> np.ndarray:
                k, sign = move
                R = Rotation.from_rotvec(np.radians(sign * step) * axes_o[:, k]).as_matrix()
                D = np.eye(4)
                D[:3, :3] = R
                D[:3, 3] = centre_o[:, k] - R @ centre_o[:, k]
                return T @ D

            moves = [(k, sign) for k in range(axes_o.shape[1]) for sign in (-1.0, 1.0)]
            improved, sweeps, back = True, 0, None
            while improved and sweeps < max_sweeps:
                sweeps += 1
                T_best, s_best, improved, back = self._sweep(T_best, s_best, moves, back, turned)
        return T_best, s_best

    def _scores(self, poses: list[np.ndarray]) -> list[RenderScore]:
        """``score`` of each pose: here one by one, or by ``score_many`` (the poses at once, in other
        processes too); the latter's scores are kept as this renderer's own (they are the same)."""
        if self.score_many is None:
            return [self.score(T) for T in poses]
        out = self.score_many(poses)
        for T, sc in zip(poses, out):
            self._scores_by_key.setdefault(self._score_key(T), sc)
        return out

    def _sweep(self, T_best: np.ndarray, s_best: RenderScore, moves: list[tuple[int, float]],
               back: tuple[int, float] | None, apply) -> tuple[np.ndarray, RenderScore, bool, tuple | None]:
        """One sweep of a coordinate search: each of ``moves`` in turn (``apply(T, move)``), taken when it
        improves the score; ``back`` (the move undoing the last one taken: the pose it left, which
        scored lower) is skipped.

        With ``score_many`` the remaining moves are scored at once from the current pose and the
        first that improves is taken, then the rest again from there: the same moves taken, the
        same poses, as one at a time.

        Returns:
            ``(T_best, s_best, improved, back)``.
        """
        improved = False
        i = 0
        while i < len(moves):
            todo = [j for j in range(i, len(moves)) if moves[j] != back]
            if not todo:
                break
            if self.score_many is None:
                todo = todo[:1]
            poses = [apply(T_best, moves[j]) for j in todo]
            scores = self._scores(poses)
            hit = next((n for n, sc in enumerate(scores) if sc.total > s_best.total + 1e-6), None)
            if hit is None:
                if self.score_many is not None:
                    break
                i = todo[0] + 1
                continue
            axis, sign = moves[todo[hit]]
            T_best, s_best, improved, back = poses[hit], scores[hit], True, (axis, -sign)
            i = todo[hit] + 1
        return T_best, s_best, improved, back


def _bbox_window(m: np.ndarray, margin: int) -> tuple[slice, slice]:
    """``(rows, cols)`` slices of the bounding box of ``m`` grown by ``margin`` [px] (the whole array when ``m`` is empty)."""
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if not len(rows):
        return slice(None), slice(None)
    return (slice(max(rows[0] - margin, 0), rows[-1] + margin + 1),
            slice(max(cols[0] - margin, 0), cols[-1] + margin + 1))


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 1e-9 else 0.0
