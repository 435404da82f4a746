"""Monocular depth: the ``DepthEstimator`` protocol, its settings and the real-model adapter.

A monocular depth model sees only the edited image and returns depth up to an
unknown affine map; ``alignment.py`` recovers that map on the visible anchor.

Backends (``DepthConfig.backend``; built by ``imengine_core.backends.make_depth_estimator``):
    ``simulated``: the offline benchmark stand-in (``simulated/depth.py``), which corrupts
        the edited scene's true depth; its settings are the fields of ``DepthConfig``.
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

from ..errors import ImEngineError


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
    """``estimate(image, sidecar, rng) -> (H, W) float32`` depth up to an affine map.

    ``sidecar`` is the editor's backend-private data (``EditedImage.sidecar``), passed through
    unread: only the simulated depth looks inside it; real models ignore it.
    """

    name: str

    def estimate(
        self, image: np.ndarray, sidecar: Mapping | None = None, rng: np.random.Generator | None = None
    ) -> np.ndarray: ...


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
        d_t = torch.nn.functional.interpolate(pred[:, None], size=img.shape[:2], mode="bicubic", align_corners=False)
        d = d_t[0, 0].float().cpu().numpy()
        if self.config.output == "disparity":
            # Relative models predict affine-ambiguous disparity; inverting it leaves a
            # scale the anchor alignment absorbs (a disparity shift it cannot).
            d = 1.0 / np.maximum(d - d.min() + 1e-3 * max(float(np.ptp(d)), 1e-6), 1e-6)
        return d.astype(np.float32)

