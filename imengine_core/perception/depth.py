"""Monocular depth backends: the ``DepthEstimator`` protocol and its implementations.

A monocular depth model sees only the edited image and returns depth up to an
unknown affine map; ``alignment.py`` recovers that map on the visible anchor.

Backends:
    ``simulated``: the offline benchmark stand-in. It reads the edited scene's true
        z-depth from the simulated editor's sidecar (``sidecar["depth"]``; no other
        backend reads the sidecar) and corrupts it the way a monocular network
        errs: a smooth low-frequency multiplicative warp, Gaussian noise, bleeding
        across depth discontinuities, then an unknown affine ``s·D + b``.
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
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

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
    model_path: str | None = None
    output: Literal["depth", "disparity"] = "depth"
    device: str = "cpu"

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


class SimulatedDepth:
    """Benchmark monocular depth: the true depth through warp, noise, edge bleeding and an affine.

    The draws of the last call are kept in ``last_affine`` (scale, shift) for tests and
    reports only; perception must not read them (alignment recovers them).
    """

    name = "simulated"

    def __init__(self, config: DepthConfig | None = None):
        self.config = config or DepthConfig()
        self.last_affine: tuple[float, float] | None = None

    def estimate(
        self, image: np.ndarray, sidecar: Mapping | None = None, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Corrupted depth ``(H, W)`` float32 [affine-ambiguous m].

        Args:
            image: edited image ``(H, W, 3)`` (only its size is used).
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
        d = d * (1.0 + c.warp_amplitude * low_frequency_field(d.shape, c.warp_cells, rng))
        d = d + rng.normal(0.0, c.noise_std, size=d.shape).astype(np.float32)
        d = bleed_edges(d, c.bleed_px, c.edge_threshold)
        s = float(np.exp(rng.uniform(np.log(c.scale_range[0]), np.log(c.scale_range[1]))))
        b = float(rng.uniform(*c.shift_range))
        self.last_affine = (s, b)
        return (s * d + b).astype(np.float32)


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
