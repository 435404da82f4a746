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

from dataclasses import dataclass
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
    """

    change_threshold: float = 18.0
    blur_px: float = 1.5
    appearance_ratio: float = 1.0
    grabcut_iters: int = 4
    margin_px: int = 20


def photometric_gain(edited: np.ndarray, s0: np.ndarray, ignore: np.ndarray | None = None) -> np.ndarray:
    """Per-channel gain ``(3,)`` with ``edited ≈ gain · s0``: the median ratio over unchanged-looking pixels."""
    e = edited.reshape(-1, 3).astype(np.float64)
    s = s0.reshape(-1, 3).astype(np.float64)
    ok = (s > 20).all(axis=1) & (e > 5).all(axis=1)
    if ignore is not None:
        ok &= ~ignore.reshape(-1)
    if ok.sum() < 100:
        return np.ones(3)
    return np.median(e[ok] / s[ok], axis=0)


def change_mask(edited: np.ndarray, s0: np.ndarray, config: SegmentationConfig = SegmentationConfig()) -> np.ndarray:
    """Boolean ``(H, W)`` mask of pixels that differ between the edit and ``s0`` after gain correction."""
    if edited.shape != s0.shape:
        raise ImEngineError(f"edited image {edited.shape} and s0 {s0.shape} differ in shape")
    gain = photometric_gain(edited, s0)
    ref = np.clip(s0.astype(np.float32) * gain[None, None].astype(np.float32), 0, 255)
    a = cv2.GaussianBlur(edited.astype(np.float32), (0, 0), config.blur_px)
    b = cv2.GaussianBlur(ref, (0, 0), config.blur_px)
    diff = np.linalg.norm(a - b, axis=2)
    m = (diff > config.change_threshold).astype(np.uint8)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return m.astype(bool)


class AppearanceModel:
    """Hue–saturation histograms of the target and of the background; ``ratio(image)`` per pixel."""

    def __init__(self, target_images: list[np.ndarray], target_masks: list[np.ndarray],
                 background: np.ndarray, background_mask: np.ndarray, bins: tuple[int, int] = (30, 32)):
        self.bins = bins
        self.h_t = self._hist(target_images, target_masks)
        self.h_b = self._hist([background], [background_mask])

    def _hist(self, images, masks) -> np.ndarray:
        h = np.zeros(self.bins, np.float32)
        for img, m in zip(images, masks):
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


def segment_target_classic(
    edited: np.ndarray,
    s0: np.ndarray,
    target_mask_s0: np.ndarray,
    appearance: AppearanceModel,
    config: SegmentationConfig = SegmentationConfig(),
) -> np.ndarray:
    """Mask ``(H, W)`` bool of the moved target in the edited image.

    Args:
        edited: ``(H, W, 3) uint8`` edited image.
        s0: ``(H, W, 3) uint8`` original render.
        target_mask_s0: the target's rendered mask in ``s0`` (the pixels it left).
        appearance: colour model of the target (``AppearanceModel``).
        config: thresholds.
    """
    changed = change_mask(edited, s0, config)
    ratio = appearance.ratio(edited)
    likely = ratio > config.appearance_ratio
    old = cv2.dilate(target_mask_s0.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    seed = changed & (~old | likely)
    seed = cv2.morphologyEx(seed.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    if seed.sum() < 20:
        raise ImEngineError("segmentation: no changed region that looks like the target")
    seed = _largest_component(seed)
    ys, xs = np.nonzero(seed)
    H, W = seed.shape
    m = config.margin_px
    y0, y1 = max(ys.min() - m, 0), min(ys.max() + m + 1, H)
    x0, x1 = max(xs.min() - m, 0), min(xs.max() + m + 1, W)
    crop = np.ascontiguousarray(cv2.cvtColor(edited[y0:y1, x0:x1], cv2.COLOR_RGB2BGR))
    gc = np.full(crop.shape[:2], cv2.GC_BGD, np.uint8)
    s = seed[y0:y1, x0:x1]
    near = cv2.dilate(s.astype(np.uint8), np.ones((2 * m // 2 + 1,) * 2, np.uint8)).astype(bool)
    gc[near] = cv2.GC_PR_BGD
    gc[s] = cv2.GC_PR_FGD
    core = cv2.erode(s.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & (ratio[y0:y1, x0:x1] > 1.0)
    gc[core] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(crop, gc, None, bgd, fgd, config.grabcut_iters, cv2.GC_INIT_WITH_MASK)
    fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    out = np.zeros_like(seed)
    out[y0:y1, x0:x1] = fg
    out = cv2.morphologyEx(out.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
    return _largest_component(out)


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
