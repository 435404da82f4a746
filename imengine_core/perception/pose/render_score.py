"""Render-and-compare scoring of goal-pose hypotheses.

A hypothesis ``T_wo`` is rendered (MuJoCo, the target alone, the goal camera cropped
round the target mask) and compared with the observation on these cues:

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
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .render_crop import CropRenderer


@dataclass(frozen=True)
class RenderScore:
    """Cues of one hypothesis (all in [0, 1] but ``appearance`` in [-1, 1]).

    Attributes:
        silhouette: occlusion-aware silhouette IoU.
        depth: fraction of overlap pixels with rendered depth within tolerance of the goal depth.
        appearance: grey-level NCC on the overlap.
        total: combined score (higher is better).
        composite: share of the edit's change from ``s0`` the pose explains, in [-1, 1] (0 without ``s0``).
    """

    silhouette: float
    depth: float
    appearance: float
    total: float
    composite: float = 0.0


class RenderScorer(CropRenderer):
    """Scores poses of the target against the observation on the cues above (``score``)."""

    def score(self, T_wo: np.ndarray) -> RenderScore:
        """Silhouette, depth, appearance (and composite) agreement of the pose ``T_wo``."""
        key = self._score_key(T_wo)
        hit = self._scores_by_key.get(key)
        if hit is None:
            hit = self._scores_by_key[key] = self._score(T_wo)
        return hit

    def _score_key(self, T_wo: np.ndarray) -> tuple:
        return (np.ascontiguousarray(T_wo, dtype=float).tobytes(), self.scale, self.blur, self.depth_tolerance,
                self.occlusion_tolerance, self.appearance_weight, self.composite_weight, self.composite_cap,
                self.depth_smoothing_px, self.floor_z, self.camera.width, self.camera.height, self.x0, self.y0)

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
            front = (m_r if self.scene_depth is None
                     else m_r & ((self.scene_depth <= 0) | (d_r < self.scene_depth + 0.002)))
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

    def composite(self, rgb: np.ndarray, seen: np.ndarray,
                  window: tuple[slice, slice] = (slice(None), slice(None))) -> np.ndarray:
        """``(h, w, 3) float32``: the rendered target laid over ``s0`` where it is ``seen`` (in front of the scene).

        ``rgb`` and ``seen`` may be a ``window`` of the crop (``(rows, cols)`` slices); the
        composite is then of that window.
        """
        r = rgb.astype(np.float32)
        assert self.bg is not None  # a composite needs ``scene_rgb``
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


def _bbox_window(m: np.ndarray, margin: int) -> tuple[slice, slice]:
    """``(rows, cols)`` slices of the bounding box of ``m`` grown by ``margin`` [px] (the whole array
    when ``m`` is empty)."""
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
