"""Target segmentation in the edited image.

``classic`` (default) reads pixels only (never the editor's sidecar):

1. *Change detection* against ``s0``: the edit's global photometric change is
   undone by a robust per-channel gain, then the blurred colour difference is
   thresholded. Pixels the target covered in ``s0`` are changed too (the target
   left them); they count only where the appearance model says "target".
2. *Appearance model*: a hue–saturation histogram of the target learned from its
   rendered templates, against one of the ``s0`` background, gives a per-pixel
   likelihood ratio (``cv2.calcBackProject``).
3. *GrabCut* (OpenCV) refines the seed in a crop around it; the largest
   connected component is kept.

``sam``: SAM through ``transformers`` (``SamModel``), prompted with a box, from a local folder.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from ..errors import ImEngineError


@dataclass(frozen=True)
class SegmentationConfig:
    """Settings of the classic segmenter.

    Attributes:
        change_threshold: colour difference [0-255 units] that counts as changed.
        blur_px: Gaussian sigma [px] applied before differencing.
        appearance_ratio: target/background likelihood ratio needed inside the old target region.
        grabcut_iters: GrabCut iterations.
        margin_px: crop margin around the seed [px].
        min_area_px: changed components smaller than this [px] are noise.
        min_change_threshold: lowest adaptive change threshold [0-255 units].
        noise_factor: adaptive threshold over the 95th percentile of the colour difference [-].
        uncovered_px: distance [px] around the target's old place where a removed shadow may brighten the scene.
        shadow_min_ratio: darkest brightness ratio (edit / s0) still read as a shadow [-].
        shadow_max_ratio: brightness ratio below which a same-chromaticity change is a shadow [-].
        shadow_chroma: largest relative spread of the channel ratios of a shadow [-].
        thin_fraction: a fine change mask (``thin_structure_mask``) whose 5x5-eroded core keeps less
            than this fraction of it is a thin structure (a 2-3 px wire: hangers keep < 0.05, scissor
            blades 0.16-0.31); GrabCut (which erodes thin parts) is then skipped and the fine mask is the answer.
        group_px: changed components within this distance [px] of the main one belong to the target.
        thin_blur_px: Gaussian sigma [px] of the fine colour difference used for thin structures.
        thin_band_px: a thin structure's mask stays within this distance [px] of its coarse seed.
        thin_half_max: a thin-structure pixel must reach this fraction of the local peak difference [-].
        thin_peak_px: window [px] over which the local peak difference of a thin structure is taken.
        thin_noise_factor: a thin-structure pixel's fine difference must exceed this multiple of
            the 95th percentile of the fine difference away from the structure [-].
        thin_dark_ratio: a thin-structure component darker than this (edit / s0 brightness) and
            of about the wall's chromaticity (spread below twice ``shadow_chroma``) and not of
            the target's colours is a shadow outline [-].
    """

    change_threshold: float = 18.0
    blur_px: float = 1.5
    appearance_ratio: float = 1.0
    grabcut_iters: int = 4
    margin_px: int = 20
    min_area_px: int = 12
    min_change_threshold: float = 8.0
    noise_factor: float = 3.0
    uncovered_px: int = 60
    shadow_min_ratio: float = 0.15
    shadow_max_ratio: float = 0.93
    shadow_chroma: float = 0.12
    thin_fraction: float = 0.1
    group_px: int = 15
    thin_blur_px: float = 0.7
    thin_band_px: int = 3
    thin_half_max: float = 0.5
    thin_peak_px: int = 7
    thin_dark_ratio: float = 0.97
    thin_noise_factor: float = 2.0


def photometric_gain(edited: np.ndarray, s0: np.ndarray, ignore: np.ndarray | None = None,
                     stride: int = 3) -> np.ndarray:
    """Per-channel gain ``(3,)`` with ``edited ≈ gain · s0``: the median ratio over unchanged-looking pixels.

    The median is taken on every ``stride``-th pixel per direction (a robust statistic
    of a global change needs no more).
    """
    e = edited[::stride, ::stride].reshape(-1, 3).astype(np.float64)
    s = s0[::stride, ::stride].reshape(-1, 3).astype(np.float64)
    ok = (s > 20).all(axis=1) & (e > 5).all(axis=1)
    if ignore is not None:
        ok &= ~np.asarray(ignore)[::stride, ::stride].reshape(-1)
    if ok.sum() < 100:
        return np.ones(3)
    return np.median(e[ok] / s[ok], axis=0)


def matched_reference(edited: np.ndarray, s0: np.ndarray,
                      sigmas: tuple[float, ...] = (0.0, 0.5, 0.8, 1.1)) -> np.ndarray:
    """``s0`` as the edit would show it unchanged: gain-corrected and blurred like the edit ``(H, W, 3) float32``.

    The edit's blur is unknown (up to 1 px); without matching it every sharp edge
    of ``s0`` (the anchor's outline) reads as a change. The blur sigma [px] among
    ``sigmas`` whose blurred ``s0`` differs least from the edit (median over pixels) is used.
    """
    gain = photometric_gain(edited, s0)
    ref = np.clip(s0.astype(np.float32) * gain[None, None].astype(np.float32), 0, 255)
    e = edited.astype(np.float32)
    gy, gx = np.gradient(ref.mean(axis=2))
    edges = np.hypot(gx, gy) > 8.0  # blur shows only at edges
    if edges.sum() < 100:
        return ref
    best: np.ndarray = ref
    best_err = np.inf
    for sg in sigmas:
        r = cv2.GaussianBlur(ref, (0, 0), sg) if sg > 0 else ref
        err = float(np.median(np.abs(r - e)[edges]))
        if err < best_err:
            best, best_err = r, err
    return best


def _remove_small(mask: np.ndarray, min_area: int) -> np.ndarray:
    """Drops connected components smaller than ``min_area`` [px] (keeps thin but long structures)."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    return keep[lab]  # type: ignore[index]  # cv2 stub: labels typed as any Mat


def shadow_mask(edited: np.ndarray, reference: np.ndarray, config: "SegmentationConfig") -> np.ndarray:
    """``(H, W)`` bool pixels that are a darker copy of the reference: a cast shadow, not an object.

    A shadow scales all channels by about the same factor below one; an object of
    another colour changes the chromaticity.

    Args:
        edited: ``(H, W, 3) float32`` blurred edited image.
        reference: ``(H, W, 3) float32`` blurred, gain-corrected ``s0``.
        config: ``shadow_min_ratio``, ``shadow_max_ratio`` and ``shadow_chroma``.
    """
    ratio = (edited + 1.0) / (reference + 1.0)
    # Per-channel planes: element-wise operations on them are several times faster than
    # numpy's reductions over the 3-long channel axis (and add in the same order).
    r0, r1, r2 = ratio[..., 0], ratio[..., 1], ratio[..., 2]
    mean = (r0 + r1 + r2) / np.float32(3.0)
    spread = (np.maximum(np.maximum(r0, r1), r2) - np.minimum(np.minimum(r0, r1), r2)) / np.maximum(mean, 1e-3)
    return (mean > config.shadow_min_ratio) & (mean < config.shadow_max_ratio) & (spread < config.shadow_chroma)


def change_mask(edited: np.ndarray, s0: np.ndarray, config: SegmentationConfig = SegmentationConfig(),
                drop_shadows: bool = False, uncovered: np.ndarray | None = None) -> np.ndarray:
    """Boolean ``(H, W)`` mask of pixels that differ between the edit and ``s0`` after gain correction.

    The threshold adapts to the image's noise: ``min(change_threshold,
    max(min_change_threshold, noise_factor · p95))`` of the colour difference, since
    the changed region is a small part of the image.

    Args:
        edited: ``(H, W, 3) uint8`` edited image.
        s0: ``(H, W, 3) uint8`` original render.
        config: thresholds.
        drop_shadows: leave out pixels that are only darker (``shadow_mask``).
        uncovered: ``(H, W)`` bool region where a shadow of ``s0`` may have been removed by
            the edit (around the target's old place); there pixels that are only brighter are left out too.
    """
    if edited.shape != s0.shape:
        raise ImEngineError(f"edited image {edited.shape} and s0 {s0.shape} differ in shape")
    gain = photometric_gain(edited, s0)
    ref = np.clip(s0.astype(np.float32) * gain[None, None].astype(np.float32), 0, 255)
    a = cv2.GaussianBlur(edited.astype(np.float32), (0, 0), config.blur_px)
    b = cv2.GaussianBlur(ref, (0, 0), config.blur_px)
    d = a - b
    diff = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])  # colour distance
    thr = min(config.change_threshold,
              max(config.min_change_threshold, config.noise_factor * float(np.percentile(diff, 95))))
    m = diff > thr
    if drop_shadows:
        m &= ~shadow_mask(a, b, config)
        if uncovered is not None:
            m &= ~(uncovered & shadow_mask(b, a, config))
    # Small specks are removed by area, not by a morphological opening, which would
    # erase thin structures (a hanger's wire is 2-3 px wide).
    return _remove_small(m, config.min_area_px)


def thin_structure_mask(edited: np.ndarray, s0: np.ndarray, seed: np.ndarray,
                        config: SegmentationConfig = SegmentationConfig(),
                        likely: np.ndarray | None = None) -> np.ndarray:
    """Pixel-accurate ``(H, W)`` bool mask of a thin structure (a wire) around its coarse seed.

    Change detection differences blurred images, which widens a 2-3 px wire by the
    blur and by its anti-aliased, partly covered edge pixels: a mask from it is
    twice the wire's width. Here a pixel belongs to the structure when its fine
    colour difference (``thin_blur_px``) reaches ``thin_half_max`` of the local
    peak difference (the full width at half maximum of the wire's profile, i.e.
    the pixel is at least half covered) and stands out of the noise; pixels that
    are a darker copy of ``s0`` (the wire's cast shadow) count only where they
    are the local peak themselves (a grey wire on a grey wall is "shadow-like" too).

    Args:
        edited: ``(H, W, 3) uint8`` edited image.
        s0: ``(H, W, 3) uint8`` original render.
        seed: ``(H, W)`` bool coarse mask of the structure (from ``change_mask``).
        config: ``thin_blur_px``, ``thin_band_px``, ``thin_half_max``, ``thin_peak_px``, noise settings.
        likely: ``(H, W)`` bool pixels of the target's colours (appearance model); with it,
            dark components not of the target's colours (shadow outlines) are dropped.
    """
    ref = matched_reference(edited, s0)
    a = cv2.GaussianBlur(edited.astype(np.float32), (0, 0), config.thin_blur_px)
    b = cv2.GaussianBlur(ref, (0, 0), config.thin_blur_px)
    diff = np.linalg.norm(a - b, axis=2)
    kb = np.ones((2 * config.thin_band_px + 1,) * 2, np.uint8)
    band = cv2.dilate(seed.astype(np.uint8), kb).astype(bool)
    far = ~cv2.dilate(band.astype(np.uint8), np.ones((31, 31), np.uint8)).astype(bool)
    noise = float(np.percentile(diff[far], 95)) if far.any() else config.min_change_threshold
    # A shadow's soft edge is only slightly darker than the wall: next to a clear shadow,
    # any same-chromaticity darkening belongs to it.
    strict = shadow_mask(a, b, config)
    # The local peak is the structure's, not its cast shadow's: a dark shadow a few pixels
    # beside a light wire differs more from the wall than the wire does and would put the
    # wire below half of the peak.
    kp = np.ones((config.thin_peak_px,) * 2, np.uint8)
    peak = cv2.dilate(np.where(band, diff, 0.0).astype(np.float32), kp)
    peak_own = cv2.dilate(np.where(band & ~strict, diff, 0.0).astype(np.float32), kp)
    m = band & (diff > config.thin_noise_factor * noise) & (diff >= config.thin_half_max * peak_own)
    soft = shadow_mask(a, b, replace(config, shadow_max_ratio=1.0, shadow_chroma=1.5 * config.shadow_chroma))
    near = cv2.dilate(strict.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    shadow = (strict | (soft & near)) & (diff < 0.9 * peak)
    m = _remove_small(m & ~shadow, config.min_area_px)
    if likely is None:
        return m
    # What is left of a shadow are pieces of its outline: darker on average, about
    # the wall's chromaticity, and not of the target's colours. Such components are dropped.
    n, lab = cv2.connectedComponents(m.astype(np.uint8), connectivity=8)
    ratio = (a + 1.0) / (b + 1.0)
    bright = ratio.mean(axis=2)
    spread = (ratio.max(axis=2) - ratio.min(axis=2)) / np.maximum(bright, 1e-3)
    cnt = np.maximum(np.bincount(lab.ravel(), minlength=n), 1)

    def comp_mean(x: np.ndarray) -> np.ndarray:
        return np.bincount(lab.ravel(), weights=x.ravel().astype(float), minlength=n) / cnt

    drop = ((comp_mean(bright) < config.thin_dark_ratio) & (comp_mean(spread) < 2.0 * config.shadow_chroma)
            & (comp_mean(likely) < 0.5))
    drop[0] = True
    return ~drop[lab] & m  # type: ignore[index]  # cv2 stub: labels typed as any Mat


class AppearanceModel:
    """Hue–saturation histograms of the target and of the background; ``ratio(image)`` per pixel."""

    def __init__(self, target_images: list[np.ndarray], target_masks: list[np.ndarray],
                 background: np.ndarray, background_mask: np.ndarray, bins: tuple[int, int] = (30, 32)):
        self.bins = bins
        self.h_t = self._hist(target_images, target_masks)
        self.h_b = self._hist([background], [background_mask])

    def _hist(self, images, masks) -> np.ndarray:
        h: np.ndarray = np.zeros(self.bins, np.float32)
        for img, m in zip(images, masks, strict=False):
            hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2HSV)
            h += cv2.calcHist([hsv], [0, 1], m.astype(np.uint8), list(self.bins), [0, 180, 0, 256])
        h = cv2.GaussianBlur(h, (0, 0), 1.0)
        return h / max(float(h.sum()), 1e-9)

    def ratio(self, image: np.ndarray) -> np.ndarray:
        """Likelihood ratio ``p(colour | target) / p(colour | background)`` ``(H, W)``."""
        hsv = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV)
        r = (self.h_t + 1e-6) / (self.h_b + 1e-6)
        back = cv2.calcBackProject([hsv], [0, 1], r.astype(np.float32), [0, 180, 0, 256], scale=1)
        return back


def _largest_component(mask: np.ndarray) -> np.ndarray:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return mask.astype(bool)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return lab == k


def _grouped_component(mask: np.ndarray, group_px: int, likely: np.ndarray | None = None) -> np.ndarray:
    """The best group of components (components closer than ``group_px`` join), as a mask.

    Groups are ranked by area, weighted by the fraction of their pixels the appearance
    model (``likely``) calls target, if given.
    """
    k = np.ones((2 * group_px + 1,) * 2, np.uint8)
    n, lab = cv2.connectedComponents(cv2.dilate(mask.astype(np.uint8), k), connectivity=8)
    if n <= 1:
        return mask.astype(bool)
    lab = np.where(mask, lab, 0)
    area = np.bincount(lab.ravel(), minlength=n).astype(float)
    score = area.copy()
    if likely is not None:
        score *= 0.1 + np.bincount(lab.ravel(), weights=likely.ravel().astype(float), minlength=n) / np.maximum(area, 1)
    score[0] = -1
    return lab == int(np.argmax(score))


def segment_target_classic(
    edited: np.ndarray,
    s0: np.ndarray,
    target_mask_s0: np.ndarray,
    appearance: AppearanceModel,
    config: SegmentationConfig = SegmentationConfig(),
) -> np.ndarray:
    """Mask ``(H, W)`` bool of the moved target in the edited image.

    Change against ``s0`` without cast shadows; where the target stood in ``s0`` a
    change counts only if the appearance model says "target" (elsewhere the target
    left, uncovering the background). Nearby changed components are grouped (a thin
    wire breaks into pieces), then GrabCut refines the seed in a crop, except for
    thin structures, which GrabCut would erode; there the seed itself is the mask.

    Args:
        edited: ``(H, W, 3) uint8`` edited image.
        s0: ``(H, W, 3) uint8`` original render.
        target_mask_s0: the target's rendered mask in ``s0`` (the pixels it left).
        appearance: colour model of the target (``AppearanceModel``).
        config: thresholds.
    """
    ratio = appearance.ratio(edited)
    likely = ratio > config.appearance_ratio
    old = cv2.dilate(target_mask_s0.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    k_unc = np.ones((2 * config.uncovered_px + 1,) * 2, np.uint8)
    uncovered = cv2.dilate(target_mask_s0.astype(np.uint8), k_unc).astype(bool)
    changed = change_mask(edited, s0, config, drop_shadows=True, uncovered=uncovered)
    seed = changed & (~old | likely)
    seed = _remove_small(seed, config.min_area_px)
    if seed.sum() < 20:
        raise ImEngineError("segmentation: no changed region that looks like the target")
    seed = _grouped_component(seed, config.group_px, likely)
    core = cv2.erode(seed.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    # Thinness is judged on the fine mask: the blurred seed of a 2-3 px wire is wide enough to survive the erosion.
    # In a crop round the seed (with room for the noise estimate away from it).
    ys, xs = np.nonzero(seed)
    H, W = seed.shape
    pad = 64
    cy0, cy1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, H)
    cx0, cx1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, W)
    cs = (slice(cy0, cy1), slice(cx0, cx1))
    fine = np.zeros_like(seed)
    fine[cs] = thin_structure_mask(edited[cs], s0[cs], seed[cs], config, likely[cs])
    fine_core = cv2.erode(fine.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    if fine.any() and fine_core.sum() < config.thin_fraction * fine.sum():
        return _grouped_component(fine, config.group_px)
    ys, xs = np.nonzero(seed)
    H, W = seed.shape
    m = config.margin_px
    y0, y1 = max(ys.min() - m, 0), min(ys.max() + m + 1, H)
    x0, x1 = max(xs.min() - m, 0), min(xs.max() + m + 1, W)
    crop = np.ascontiguousarray(cv2.cvtColor(edited[y0:y1, x0:x1], cv2.COLOR_RGB2BGR))
    gc = np.full(crop.shape[:2], cv2.GC_BGD, np.uint8)
    sd = seed[y0:y1, x0:x1]
    near = cv2.dilate(sd.astype(np.uint8), np.ones((2 * m // 2 + 1,) * 2, np.uint8)).astype(bool)
    gc[near] = cv2.GC_PR_BGD
    gc[sd] = cv2.GC_PR_FGD
    gc[core[y0:y1, x0:x1] & (ratio[y0:y1, x0:x1] > 1.0)] = cv2.GC_FGD
    # Unchanged pixels (and shadows) are background for sure: GrabCut must not grow into them.
    unchanged = ~changed[y0:y1, x0:x1]
    gc[unchanged & ~sd] = cv2.GC_BGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(0)  # GrabCut's GMM init draws from OpenCV's global RNG: fix it, or masks vary per call
    # cv2's stub does not allow ``rect=None`` (unused with GC_INIT_WITH_MASK).
    cv2.grabCut(crop, gc, None, bgd, fgd, config.grabcut_iters, cv2.GC_INIT_WITH_MASK)  # type: ignore[call-overload]
    fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    out = np.zeros_like(seed)
    out[y0:y1, x0:x1] = fg
    out = cv2.morphologyEx(out.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
    return _grouped_component(out, config.group_px)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    u = (a | b).sum()
    return float((a & b).sum() / u) if u else 1.0


class SamSegmenter:
    """SAM (``transformers.SamModel``) from a local folder, prompted with a box ``(x0, y0, x1, y1)`` [px]."""

    name = "sam"

    def __init__(self, model_path: str | Path, device: str = "cpu"):
        from transformers import SamModel, SamProcessor

        path = Path(model_path)
        if not path.is_dir():
            raise ImEngineError(f"sam segmenter: model_path '{path}' is not a folder")
        self.device = device
        self.processor = SamProcessor.from_pretrained(path, local_files_only=True)
        self.model = SamModel.from_pretrained(path, local_files_only=True).to(device).eval()

    def segment(self, image: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
        """Best-scoring mask ``(H, W)`` bool for the object in ``box``."""
        import torch

        img = np.asarray(image)
        inputs = self.processor(images=img, input_boxes=[[list(map(float, box))]], return_tensors="pt").to(self.device)
        with torch.no_grad():
            out = self.model(**inputs, multimask_output=True)
        masks = self.processor.image_processor.post_process_masks(
            out.pred_masks.cpu(), inputs["original_sizes"].cpu(), inputs["reshaped_input_sizes"].cpu()
        )[0]  # (boxes, 3, H, W)
        k = int(torch.argmax(out.iou_scores[0, 0]))
        return masks[0, k].numpy().astype(bool)
