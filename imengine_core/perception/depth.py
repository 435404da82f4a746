"""Monocular depth backends: the ``DepthEstimator`` protocol and its implementations.

A monocular depth model sees only the edited image and returns depth up to an
unknown affine map; ``alignment.py`` recovers that map on the visible anchor.

Backends:
    ``simulated``: the offline benchmark stand-in. It reads the edited scene's true
        z-depth from the simulated editor's sidecar (``sidecar["depth"]``; no other
        backend reads the sidecar) and corrupts it the way a monocular network
        errs. Two corruption families (``DepthConfig.corruption``):

        * ``affine`` (default, the benchmark definition): a smooth low-frequency
          multiplicative warp, Gaussian noise, bleeding across depth discontinuities,
          then an unknown affine ``s·D + b``. This is the form ``alignment.py`` assumes.
        * ``nonlinear``: one that no affine (nor smooth-scale) map undoes: a random
          monotone curve of depth (a power law and a disparity shift), a relative
          bias per object (segments of the sidecar depth cut at discontinuities and
          creases, ``object_segments``), the same warp, noise and bleeding, holes
          (``NaN``: random blobs, drawn towards low-texture and specular pixels of the
          image), then the unknown affine.
    ``depth_anything``: Depth Anything through ``transformers``, weights from a
        local folder (``model_path``); no download at run time.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import cv2
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from scipy import ndimage

from ..errors import ImEngineError

SIDECAR_DEPTH_KEY = "depth"


class DepthConfig(BaseModel):
    """Depth backend settings (YAML: ``--depth-config``).

    The defaults of the simulated backend are the benchmark definition; changing
    them changes the benchmark.

    Attributes:
        backend: ``simulated`` or ``depth_anything``.
        scale_range: range [-] of the unknown affine scale ``s`` (``D_mono = s·D' + b``).
        shift_range: range [m] of the unknown affine shift ``b``.
        warp_amplitude: peak relative amplitude [-] of the low-frequency warp.
        warp_cells: the warp is a random ``(cells+1)²`` control grid upsampled bicubically.
        noise_std: per-pixel Gaussian noise [m] (in the metric domain, before the affine).
        bleed_px: half-width [px] of the band around depth discontinuities that is blurred.
        edge_threshold: local depth range [m] in a 3×3 window that counts as a discontinuity.
        corruption: ``affine`` (default; the benchmark definition) or ``nonlinear``; the
            fields from ``gamma_range`` to ``hole_texture_weight`` act only under ``nonlinear``.
        gamma_range: range [-] (``1 <= lo <= hi``) of the power-curve exponent ``γ`` of
            ``D_ref·(D/D_ref)^γ`` (``D_ref``: median depth); ``γ`` is drawn log-uniform in the
            range and inverted with probability 1/2 (``lo > 1``: the curve is never the identity).
        disparity_shift_range: range [-] (``0 <= lo <= hi < 1``) of the disparity shift ``δ``
            of ``1 / (1/D + δ·median(1/D))`` (a disparity model's unrecovered shift).
        object_bias: peak relative depth offset [-] per object segment: each segment's depth
            is scaled by ``1 + U(-object_bias, object_bias)``.
        object_crease: relative Laplacian of inverse depth [1/px²] (``|∇²(1/D)|·D``, 5×5) above which
            a pixel is a crease (an object standing on its support) and cuts segments.
        object_close_px: segment boundaries are dilated by this many pixels [px] to close gaps.
        object_min_px: segments smaller than this [px] join their nearest larger neighbour.
        hole_fraction: fraction [-] of the valid pixels returned as ``NaN`` (no prediction).
        hole_cells: hole blobs follow a random ``(cells+1)²`` control grid upsampled bicubically
            (more cells: smaller, more numerous blobs).
        hole_texture_weight: weight [-] of low texture (flat grey, 9×9 std of a few grey
            levels) and near-saturated (specular-like) pixels against the random blob field
            when the holes are placed; 0: blobs only.
        model_path: local folder of a ``save_pretrained`` Depth Anything model.
        output: what the network predicts: ``depth`` or ``disparity`` (inverted to depth).
        device: torch device for network backends.
    """

    model_config = ConfigDict(extra="forbid")

    backend: Literal["simulated", "depth_anything"] = "simulated"
    scale_range: tuple[float, float] = (0.5, 2.0)
    shift_range: tuple[float, float] = (-0.3, 0.3)
    warp_amplitude: float = Field(0.02, ge=0.0, le=0.5)
    warp_cells: int = Field(2, ge=1, le=16)
    noise_std: float = Field(0.003, ge=0.0, le=0.1)
    bleed_px: int = Field(3, ge=0, le=32)
    edge_threshold: float = Field(0.02, gt=0.0)
    corruption: Literal["affine", "nonlinear"] = "affine"
    gamma_range: tuple[float, float] = (1.15, 1.5)
    disparity_shift_range: tuple[float, float] = (0.0, 0.3)
    object_bias: float = Field(0.02, ge=0.0, le=0.3)
    object_crease: float = Field(0.02, gt=0.0)
    object_close_px: int = Field(2, ge=0, le=16)
    object_min_px: int = Field(50, ge=1)
    hole_fraction: float = Field(0.03, ge=0.0, le=0.5)
    hole_cells: int = Field(24, ge=1, le=256)
    hole_texture_weight: float = Field(0.5, ge=0.0, le=10.0)
    model_path: str | None = None
    output: Literal["depth", "disparity"] = "depth"
    device: str = "cpu"

    @field_validator("gamma_range")
    @classmethod
    def _check_gamma(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 1.0 <= v[0] <= v[1] <= 10.0:
            raise ValueError(f"gamma_range must satisfy 1 <= lo <= hi <= 10, got {v}")
        return v

    @field_validator("disparity_shift_range")
    @classmethod
    def _check_disparity_shift(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0.0 <= v[0] <= v[1] < 1.0:
            raise ValueError(f"disparity_shift_range must satisfy 0 <= lo <= hi < 1, got {v}")
        return v

    @model_validator(mode="after")
    def _check(self) -> "DepthConfig":
        lo, hi = self.scale_range
        if not 0 < lo <= hi:
            raise ValueError(f"scale_range must satisfy 0 < lo <= hi, got {self.scale_range}")
        if self.shift_range[0] > self.shift_range[1]:
            raise ValueError(f"shift_range must satisfy lo <= hi, got {self.shift_range}")
        if self.backend == "depth_anything" and not self.model_path:
            raise ValueError("model_path is required for backend 'depth_anything'")
        return self

    @classmethod
    def from_yaml(cls, path: str | Path) -> "DepthConfig":
        """Loads a config; an invalid field raises ``ImEngineError`` naming it."""
        data = yaml.safe_load(Path(path).read_text()) or {}
        try:
            return cls(**data)
        except ValidationError as e:
            err = e.errors()[0]
            loc = ".".join(str(x) for x in err["loc"]) or "config"
            raise ImEngineError(f"depth config {path}: field '{loc}': {err['msg']}") from None


@runtime_checkable
class DepthEstimator(Protocol):
    """``estimate(image, sidecar, rng) -> (H, W) float32`` depth up to an affine map."""

    name: str

    def estimate(
        self, image: np.ndarray, sidecar: Mapping | None = None, rng: np.random.Generator | None = None
    ) -> np.ndarray: ...


def low_frequency_field(shape: tuple[int, int], cells: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth random field ``(H, W)`` in ``[-1, 1]``: a ``(cells+1)²`` grid upsampled bicubically."""
    h, w = shape
    grid = rng.uniform(-1.0, 1.0, size=(cells + 1, cells + 1)).astype(np.float32)
    f = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
    m = np.abs(f).max()
    return f / m if m > 0 else f


def bleed_edges(depth: np.ndarray, bleed_px: int, edge_threshold: float) -> np.ndarray:
    """Blurs depth in a band of ``bleed_px`` around discontinuities (fg/bg mixing).

    Args:
        depth: ``(H, W)`` depth [m], finite.
        bleed_px: band half-width [px]; 0 returns the input.
        edge_threshold: 3×3 depth range [m] marking a discontinuity.
    """
    if bleed_px <= 0:
        return depth
    d = depth.astype(np.float32)
    k3 = np.ones((3, 3), np.uint8)
    edges = (cv2.dilate(d, k3) - cv2.erode(d, k3)) > edge_threshold
    band = cv2.dilate(edges.astype(np.uint8), np.ones((2 * bleed_px + 1,) * 2, np.uint8)).astype(bool)
    blurred = cv2.GaussianBlur(d, (0, 0), sigmaX=max(bleed_px / 1.5, 0.5))
    out = d.copy()
    out[band] = blurred[band]
    return out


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
    own = keep[lab]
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
    """

    name = "simulated"

    def __init__(self, config: DepthConfig | None = None):
        self.config = config or DepthConfig()
        self.last_affine: tuple[float, float] | None = None
        self.last_draws: dict | None = None

    def estimate(
        self, image: np.ndarray, sidecar: Mapping | None = None, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Corrupted depth ``(H, W)`` float32 [affine-ambiguous m]; ``NaN`` where there is no prediction.

        Args:
            image: edited image ``(H, W, 3)`` (its size; under ``nonlinear`` also where holes go).
            sidecar: the simulated editor's sidecar holding ``depth`` ``(H, W)`` [m].
            rng: random source of the corruption.
        """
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


class DepthAnythingDepth:
    """Depth Anything (``DepthAnythingForDepthEstimation``) loaded from a local folder."""

    name = "depth_anything"

    def __init__(self, config: DepthConfig):
        if not config.model_path:
            raise ImEngineError("depth_anything backend: field 'model_path' is required")
        from transformers import AutoImageProcessor, AutoModelForDepthEstimation

        path = Path(config.model_path)
        if not path.is_dir():
            raise ImEngineError(f"depth_anything backend: model_path '{path}' is not a folder")
        self.config = config
        self.processor = AutoImageProcessor.from_pretrained(path, local_files_only=True)
        self.model = AutoModelForDepthEstimation.from_pretrained(path, local_files_only=True).to(config.device).eval()

    def estimate(
        self, image: np.ndarray, sidecar: Mapping | None = None, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Predicted depth ``(H, W)`` float32 at the image's resolution (the sidecar is ignored)."""
        import torch

        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3:
            raise ImEngineError(f"image must be (H, W, 3), got {img.shape}")
        inputs = self.processor(images=img, return_tensors="pt").to(self.config.device)
        with torch.no_grad():
            pred = self.model(**inputs).predicted_depth  # (1, h, w)
        d = torch.nn.functional.interpolate(pred[:, None], size=img.shape[:2], mode="bicubic", align_corners=False)
        d = d[0, 0].float().cpu().numpy()
        if self.config.output == "disparity":
            # Relative models predict affine-ambiguous disparity; inverting it leaves a
            # scale the anchor alignment absorbs (a disparity shift it cannot).
            d = 1.0 / np.maximum(d - d.min() + 1e-3 * max(float(np.ptp(d)), 1e-6), 1e-6)
        return d.astype(np.float32)


def make_depth_estimator(config: DepthConfig | None = None) -> DepthEstimator:
    """Builds the backend named by ``config.backend``."""
    config = config or DepthConfig()
    if config.backend == "simulated":
        return SimulatedDepth(config)
    if config.backend == "depth_anything":
        return DepthAnythingDepth(config)
    raise ImEngineError(f"unknown depth backend '{config.backend}'")
