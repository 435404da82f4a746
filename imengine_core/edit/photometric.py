"""Photometric corruption of an edited image: exposure, colour cast, blur, noise, JPEG.

An image editor does not return the render's exact colours; these stand in for
that so perception cannot rely on pixel-exact anchors. The order follows a
camera pipeline: gain (exposure × per-channel cast), optical blur, sensor noise,
then lossy compression.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PhotometricParams:
    """What one corruption drew.

    Attributes:
        exposure: global gain (1 = unchanged).
        cast: ``(3,)`` per-channel RGB gains (1 = unchanged).
        blur_sigma: Gaussian blur standard deviation [px] (0 = none).
        noise_sigma: Gaussian noise standard deviation [fraction of 255].
        jpeg_quality: JPEG quality (0 = no compression).
    """

    exposure: float
    cast: tuple[float, float, float]
    blur_sigma: float
    noise_sigma: float
    jpeg_quality: int

    def to_dict(self) -> dict:
        d = asdict(self)
        d["cast"] = list(self.cast)
        return d


def sample_params(
    rng: np.random.Generator,
    exposure: float = 0.2,
    color_cast: float = 0.05,
    blur_sigma_max: float = 1.0,
    noise_sigma: float = 4.0 / 255.0,
    jpeg_quality: int = 85,
) -> PhotometricParams:
    """Draws corruption parameters.

    Args:
        rng: random generator.
        exposure: the gain is uniform in ``[1 - exposure, 1 + exposure]``.
        color_cast: each channel's gain is uniform in ``[1 - color_cast, 1 + color_cast]``.
        blur_sigma_max: blur sigma uniform in ``[0, blur_sigma_max]`` [px].
        noise_sigma: noise standard deviation [fraction of 255] (fixed, not drawn).
        jpeg_quality: JPEG quality in ``[1, 100]``; 0 disables compression.
    """
    gain = float(rng.uniform(1.0 - exposure, 1.0 + exposure))
    c_r, c_g, c_b = (float(c) for c in rng.uniform(1.0 - color_cast, 1.0 + color_cast, size=3))
    cast = (c_r, c_g, c_b)
    blur = float(rng.uniform(0.0, blur_sigma_max)) if blur_sigma_max > 0 else 0.0
    return PhotometricParams(gain, cast, blur, float(noise_sigma), int(jpeg_quality))


def apply(image: np.ndarray, params: PhotometricParams, rng: np.random.Generator) -> np.ndarray:
    """Corrupts an RGB image.

    Args:
        image: ``(H, W, 3) uint8`` RGB.
        params: the drawn parameters.
        rng: source of the noise.

    Returns:
        ``(H, W, 3) uint8`` RGB of the same size.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    gain = params.exposure * np.asarray(params.cast, dtype=np.float32)
    x: np.ndarray = img.astype(np.float32) * gain[None, None, :]
    if params.blur_sigma > 1e-3:
        x = cv2.GaussianBlur(x, ksize=(0, 0), sigmaX=params.blur_sigma, sigmaY=params.blur_sigma,
                             borderType=cv2.BORDER_REFLECT)
    if params.noise_sigma > 0:
        x = x + rng.normal(0.0, params.noise_sigma * 255.0, size=x.shape).astype(np.float32)
    out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    if params.jpeg_quality > 0:
        out = jpeg_roundtrip(out, params.jpeg_quality)
    return out


def jpeg_roundtrip(image: np.ndarray, quality: int) -> np.ndarray:
    """Encodes ``(H, W, 3) uint8`` RGB as JPEG at ``quality`` and decodes it again."""
    if not 1 <= quality <= 100:
        raise ValueError(f"jpeg_quality must be in [1, 100], got {quality}")
    ok, enc = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    dec = cv2.imdecode(enc, cv2.IMREAD_COLOR)
    if dec is None:
        raise ValueError("JPEG decoding failed")
    return cv2.cvtColor(dec, cv2.COLOR_BGR2RGB)


def corrupt(image: np.ndarray, rng: np.random.Generator, **ranges) -> tuple[np.ndarray, PhotometricParams]:
    """Draws parameters with ``sample_params(rng, **ranges)`` and applies them; returns both."""
    params = sample_params(rng, **ranges)
    return apply(image, params, rng), params
