"""Hand mask from pixels only: change against ``s0``, a skin-colour model, GrabCut.

1. ``change_mask`` (gain-corrected difference to ``s0``) finds what the edit changed;
2. shadows are dropped: changed pixels whose chromaticity matches ``s0``'s and that
   only got darker, unless the aligned depth puts them well in front of the rendered
   scene (``in_front``): a shadow lies on the surface it darkens, while a dark skin tone
   over a wooden table is also "darker, same chromaticity", but centimetres above it;
3. a skin-colour model (the YCrCb skin locus of Chai & Ngan, Cr ∈ [133, 173],
   Cb ∈ [77, 127]) keeps the skin-coloured changes as the seed;
4. GrabCut in the seed's box (seed = probable foreground, its erosion = sure
   foreground, unchanged pixels = sure background) gives the final mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .segmentation import change_mask, photometric_gain


@dataclass(frozen=True)
class HandMaskConfig:
    """Settings of the hand segmenter.

    Attributes:
        cr_range: skin locus Cr bounds (OpenCV YCrCb, 0–255).
        cb_range: skin locus Cb bounds.
        shadow_chroma: chromaticity distance below which a darker pixel is a shadow.
        grabcut_iters: GrabCut iterations.
        margin_px: box margin around the seed [px].
        min_pixels: smallest accepted seed [px].
        front_tol: a pixel whose aligned depth is this much nearer than the rendered scene's
            is in front of it, never its shadow [m] (in the drill test scene 99 % of the unchanged
            table pixels read within 4 cm of the render after alignment on the object; the hand's
            pixels over the table 11-17 cm in front).
    """

    cr_range: tuple[int, int] = (133, 173)
    cb_range: tuple[int, int] = (77, 127)
    shadow_chroma: float = 0.025
    grabcut_iters: int = 4
    margin_px: int = 15
    min_pixels: int = 50
    front_tol: float = 0.05


def skin_likelihood_mask(image: np.ndarray, config: HandMaskConfig = HandMaskConfig()) -> np.ndarray:
    """``(H, W)`` bool: pixels inside the YCrCb skin locus."""
    ycc = cv2.cvtColor(image, cv2.COLOR_RGB2YCrCb)
    cr, cb = ycc[..., 1], ycc[..., 2]
    return ((cr >= config.cr_range[0]) & (cr <= config.cr_range[1])
            & (cb >= config.cb_range[0]) & (cb <= config.cb_range[1]))


def shadow_mask(edited: np.ndarray, s0: np.ndarray, config: HandMaskConfig = HandMaskConfig()) -> np.ndarray:
    """``(H, W)`` bool: pixels darker than (gain-corrected) ``s0`` with the same chromaticity."""
    gain = photometric_gain(edited, s0)
    ref = np.clip(s0.astype(np.float32) * gain.astype(np.float32), 0, 255) + 1.0
    e = edited.astype(np.float32) + 1.0
    ce, cr = e / e.sum(axis=2, keepdims=True), ref / ref.sum(axis=2, keepdims=True)
    same_chroma = np.linalg.norm(ce - cr, axis=2) < config.shadow_chroma
    return same_chroma & (e.sum(axis=2) < ref.sum(axis=2))


def in_front_mask(depth: np.ndarray, rendered_depth: np.ndarray, config: HandMaskConfig = HandMaskConfig()
                  ) -> np.ndarray:
    """``(H, W)`` bool: pixels whose (aligned) ``depth`` [m] is nearer than the rendered depth by
    more than ``front_tol`` (background pixels, depth 0 in the render, never are)."""
    d, r = np.asarray(depth, float), np.asarray(rendered_depth, float)
    return (r > 0) & np.isfinite(d) & (d > 0) & (r - d > config.front_tol)


def hand_mask(edited: np.ndarray, s0: np.ndarray, config: HandMaskConfig = HandMaskConfig(),
              in_front: np.ndarray | None = None) -> np.ndarray:
    """``(H, W)`` bool mask of the inserted hand (empty when no skin-coloured change is found).

    Args:
        edited: ``(H, W, 3) uint8`` edited image.
        s0: ``(H, W, 3) uint8`` original render.
        config: settings.
        in_front: ``(H, W)`` bool pixels known to lie in front of the rendered scene
            (``in_front_mask``), which are never taken for shadows.
    """
    changed = change_mask(edited, s0)
    shadow = shadow_mask(edited, s0, config)
    if in_front is not None:
        shadow &= ~np.asarray(in_front, bool)
    seed = changed & ~shadow & skin_likelihood_mask(edited, config)
    seed = cv2.morphologyEx(seed.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(seed.astype(np.uint8), connectivity=8)
    if n <= 1 or stats[1:, cv2.CC_STAT_AREA].max() < config.min_pixels:
        return np.zeros(seed.shape, dtype=bool)
    # Keep the components of at least 10 % of the largest (the hand may be split by the object).
    big = 1 + np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= 0.1 * stats[1:, cv2.CC_STAT_AREA].max())
    seed = np.isin(lab, big)
    ys, xs = np.nonzero(seed)
    h, w = seed.shape
    m = config.margin_px
    x0, x1, y0, y1 = max(xs.min() - m, 0), min(xs.max() + m + 1, w), max(ys.min() - m, 0), min(ys.max() + m + 1, h)
    gc = np.full(seed.shape, cv2.GC_BGD, np.uint8)
    gc[y0:y1, x0:x1] = np.where(changed[y0:y1, x0:x1], cv2.GC_PR_FGD, cv2.GC_PR_BGD)
    gc[seed] = cv2.GC_PR_FGD
    sure = cv2.erode(seed.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    gc[sure] = cv2.GC_FGD
    gc[~changed & ~seed] = cv2.GC_BGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    img = cv2.cvtColor(edited, cv2.COLOR_RGB2BGR)
    cv2.setRNGSeed(0)  # GrabCut's GMM init draws from OpenCV's global RNG: fix it, or masks vary per call
    # cv2's stub does not allow ``rect=None`` (unused with GC_INIT_WITH_MASK).
    cv2.grabCut(img, gc, None, bgd, fgd, config.grabcut_iters, cv2.GC_INIT_WITH_MASK)  # type: ignore[call-overload]
    return (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
