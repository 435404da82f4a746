"""The simulated monocular depth: the offline benchmark stand-in for Depth Anything.

It reads the edited scene's true z-depth (the simulated editors' sealed sidecar,
``sealed/sidecar.py``) and corrupts it the way a monocular network errs. Two
corruption families (``DepthConfig.corruption``):

* ``affine`` (default, the benchmark definition): a smooth low-frequency
  multiplicative warp, Gaussian noise, bleeding across depth discontinuities,
  then an unknown affine ``s·D + b``. This is the form ``perception/alignment.py`` assumes.
* ``nonlinear``: one that no affine (nor smooth-scale) map undoes: a random
  monotone curve of depth (a power law and a disparity shift), a relative
  bias per object (segments of the true depth cut at discontinuities and
  creases, ``object_segments``), the same warp, noise and bleeding, holes
  (``NaN``: random blobs, drawn towards low-texture and specular pixels of the
  image), then the unknown affine.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from ..errors import ImEngineError
from ..perception.depth import DepthConfig, bleed_edges
from ..sealed.sidecar import SIDECAR_DEPTH_KEY, read_sidecar


def low_frequency_field(shape: tuple[int, int], cells: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth random field ``(H, W)`` in ``[-1, 1]``: a ``(cells+1)²`` grid upsampled bicubically."""
    h, w = shape
    grid = rng.uniform(-1.0, 1.0, size=(cells + 1, cells + 1)).astype(np.float32)
    f = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
    m = np.abs(f).max()
    return f / m if m > 0 else f


def object_segments(depth: np.ndarray, edge_threshold: float, crease: float, close_px: int, min_px: int) -> np.ndarray:
    """``(H, W) int32`` labels ``0..n-1`` of the "objects" of a depth map; every pixel is labelled.

    Segments are the 4-connected regions between depth discontinuities (3×3 range above
    ``edge_threshold``) and creases (relative 5×5 Laplacian of inverse depth above
    ``crease``: where an object meets its support the depth is continuous but its
    gradient is not); the boundaries are dilated by ``close_px`` to close the gaps.
    Boundary pixels and segments under ``min_px`` join their nearest larger segment.

    Args:
        depth: ``(H, W)`` depth [m], finite and positive.
        edge_threshold: depth discontinuity [m].
        crease: crease threshold [1/px²].
        close_px: boundary dilation [px].
        min_px: smallest segment of its own [px].
    """
    d = np.asarray(depth, np.float32)
    k3 = np.ones((3, 3), np.uint8)
    cut = (cv2.dilate(d, k3) - cv2.erode(d, k3)) > edge_threshold
    inv = 1.0 / np.maximum(d, 1e-6)
    cut |= np.abs(cv2.Laplacian(inv, cv2.CV_32F, ksize=5)) / inv > crease
    if close_px > 0:
        cut = cv2.dilate(cut.astype(np.uint8), np.ones((2 * close_px + 1,) * 2, np.uint8)).astype(bool)
    n, lab = cv2.connectedComponents((~cut).astype(np.uint8), connectivity=4)
    area = np.bincount(lab.ravel(), minlength=n)
    keep = area >= min_px
    keep[0] = False  # label 0: the boundaries
    if not keep.any():
        return np.zeros(d.shape, np.int32)
    own = keep[lab]  # type: ignore[index]  # cv2 stub: labels typed as any Mat
    _, (iy, ix) = ndimage.distance_transform_edt(~own, return_indices=True)
    lab = lab[iy, ix]
    _, out = np.unique(lab, return_inverse=True)
    return out.reshape(d.shape).astype(np.int32)


def hole_mask(image: np.ndarray, valid: np.ndarray, fraction: float, cells: int, texture_weight: float,
              rng: np.random.Generator) -> np.ndarray:
    """``(H, W)`` bool pixels without a prediction: ``fraction`` of ``valid`` (to within ties).

    The pixels of highest ``blobs + texture_weight·lowtex`` are taken, with ``blobs`` a
    random smooth field (``low_frequency_field``, ``cells``) and ``lowtex`` in ``[0, 1]``
    high on flat-grey (low 9×9 standard deviation) and near-saturated pixels of ``image``.
    """
    if fraction <= 0 or not valid.any():
        return np.zeros(valid.shape, bool)
    score = low_frequency_field(valid.shape, cells, rng).astype(np.float32)
    img = np.asarray(image)
    if texture_weight > 0 and img.ndim == 3 and img.shape[2] == 3:
        g = cv2.cvtColor(np.ascontiguousarray(img, dtype=np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float32)
        mean = cv2.blur(g, (9, 9))
        std = np.sqrt(np.maximum(cv2.blur(g * g, (9, 9)) - mean * mean, 0.0))
        lowtex = np.maximum(np.exp(-std / 3.0), (g >= 245).astype(np.float32))
        lowtex = cv2.GaussianBlur(lowtex, (0, 0), sigmaX=3.0)  # regions, not speckle
        score = score + texture_weight * lowtex
    thr = np.quantile(score[valid], 1.0 - fraction)
    return valid & (score > thr)


class SimulatedDepth:
    """Benchmark monocular depth: the true depth through warp, noise, edge bleeding and an affine.

    With ``corruption: nonlinear`` also a monotone curve, per-object biases and holes
    (see the module docstring). The draws of the last call are kept in ``last_affine``
    (scale, shift) and, for ``nonlinear``, ``last_draws`` (curve, biases, segments,
    holes), for tests and reports only; perception must not read them.

    Args:
        config: the corruption settings (the defaults are the benchmark's).
        record_dir: the sealed folder the simulated editor wrote its sidecar to; read when
            ``estimate`` is given no sidecar holding ``depth`` (the build's stages).
    """

    name = "simulated"

    def __init__(self, config: DepthConfig | None = None, record_dir: str | Path | None = None):
        self.config = config or DepthConfig()
        self.record_dir = None if record_dir is None else Path(record_dir)
        self.last_affine: tuple[float, float] | None = None
        self.last_draws: dict | None = None

    def estimate(
        self, image: np.ndarray, sidecar: Mapping | None = None, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Corrupted depth ``(H, W)`` float32 [affine-ambiguous m]; ``NaN`` where there is no prediction.

        Args:
            image: edited image ``(H, W, 3)`` (its size; under ``nonlinear`` also where holes go).
            sidecar: the simulated editor's sidecar holding ``depth`` ``(H, W)`` [m]; without
                one, the sealed sidecar in ``record_dir``.
            rng: random source of the corruption.
        """
        if (sidecar is None or SIDECAR_DEPTH_KEY not in sidecar) and self.record_dir is not None:
            sidecar = read_sidecar(self.record_dir)
        if sidecar is None or SIDECAR_DEPTH_KEY not in sidecar:
            raise ImEngineError(
                "simulated depth needs the simulated editor's sidecar with 'depth'; "
                "use a real depth backend for images from other editors"
            )
        c = self.config
        rng = rng if rng is not None else np.random.default_rng()
        d = np.asarray(sidecar[SIDECAR_DEPTH_KEY], dtype=np.float32)
        if d.shape != np.asarray(image).shape[:2]:
            raise ImEngineError(f"sidecar depth {d.shape} does not match image {np.asarray(image).shape[:2]}")
        valid = np.isfinite(d) & (d > 0)
        if not valid.any():
            raise ImEngineError("sidecar depth has no valid pixel")
        d = np.where(valid, d, d[valid].max())
        if c.corruption == "nonlinear":
            return self._nonlinear(image, d, valid, rng)
        d = d * (1.0 + c.warp_amplitude * low_frequency_field(d.shape, c.warp_cells, rng))
        d = d + rng.normal(0.0, c.noise_std, size=d.shape).astype(np.float32)
        d = bleed_edges(d, c.bleed_px, c.edge_threshold)
        s = float(np.exp(rng.uniform(np.log(c.scale_range[0]), np.log(c.scale_range[1]))))
        b = float(rng.uniform(*c.shift_range))
        self.last_affine = (s, b)
        return (s * d + b).astype(np.float32)

    def _nonlinear(self, image: np.ndarray, d: np.ndarray, valid: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The ``nonlinear`` family on the filled true depth ``d`` (``valid``: the sidecar's valid pixels)."""
        c = self.config
        labels = object_segments(d, c.edge_threshold, c.object_crease, c.object_close_px, c.object_min_px)
        d = d.astype(np.float64)
        d_ref = float(np.median(d[valid]))
        gamma = float(np.exp(rng.uniform(np.log(c.gamma_range[0]), np.log(c.gamma_range[1]))))
        if rng.random() < 0.5:
            gamma = 1.0 / gamma
        delta = float(rng.uniform(*c.disparity_shift_range))
        # Monotone curve: a power law about the median depth, then a disparity shift.
        d = d_ref * (d / d_ref) ** gamma
        d = d_ref / (d_ref / d + delta)
        bias = rng.uniform(-c.object_bias, c.object_bias, size=int(labels.max()) + 1)
        d = (d * (1.0 + bias[labels])).astype(np.float32)
        d = d * (1.0 + c.warp_amplitude * low_frequency_field(d.shape, c.warp_cells, rng))
        d = d + rng.normal(0.0, c.noise_std, size=d.shape).astype(np.float32)
        d = bleed_edges(d, c.bleed_px, c.edge_threshold)
        holes = hole_mask(image, valid, c.hole_fraction, c.hole_cells, c.hole_texture_weight, rng)
        s = float(np.exp(rng.uniform(np.log(c.scale_range[0]), np.log(c.scale_range[1]))))
        b = float(rng.uniform(*c.shift_range))
        self.last_affine = (s, b)
        self.last_draws = {"gamma": gamma, "disparity_shift": delta, "depth_ref": d_ref, "labels": labels,
                           "object_bias": bias, "holes": holes}
        out = (s * d + b).astype(np.float32)
        out[holes] = np.nan
        return out

