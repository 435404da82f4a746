"""Photometric corruption: parameters within the configured ranges, effects as drawn, deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from imengine_core.edit import photometric as ph


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    rng = np.random.default_rng(0)
    base = np.full((96, 128, 3), 120, dtype=np.uint8)
    base[20:70, 30:90] = rng.integers(40, 200, size=(50, 60, 3), dtype=np.uint8)
    return base


def test_params_within_ranges():
    rng = np.random.default_rng(1)
    for _ in range(200):
        p = ph.sample_params(rng, exposure=0.2, color_cast=0.05, blur_sigma_max=1.0, noise_sigma=4 / 255,
                             jpeg_quality=85)
        assert 0.8 <= p.exposure <= 1.2
        assert all(0.95 <= c <= 1.05 for c in p.cast)
        assert 0.0 <= p.blur_sigma <= 1.0
        assert p.noise_sigma == pytest.approx(4 / 255) and p.jpeg_quality == 85
    ps = [ph.sample_params(np.random.default_rng(s)) for s in range(200)]
    ex = np.array([p.exposure for p in ps])
    assert ex.min() < 0.85 and ex.max() > 1.15  # the whole range is used


def test_gain_only_scales_pixels(image):
    p = ph.PhotometricParams(exposure=1.1, cast=(1.0, 0.95, 1.05), blur_sigma=0.0, noise_sigma=0.0, jpeg_quality=0)
    out = ph.apply(image, p, np.random.default_rng(0))
    expect = np.clip(np.rint(image * (1.1 * np.array([1.0, 0.95, 1.05]))), 0, 255)
    # float32 arithmetic may round a value at .5 the other way
    assert np.abs(out.astype(int) - expect).max() <= 1 and np.mean(out == expect) > 0.99


def test_noise_has_the_configured_sigma(image):
    p = ph.PhotometricParams(1.0, (1.0, 1.0, 1.0), 0.0, 4 / 255, 0)
    flat = np.full((200, 200, 3), 128, dtype=np.uint8)
    out = ph.apply(flat, p, np.random.default_rng(3)).astype(float) - 128
    assert np.std(out) == pytest.approx(4.0, rel=0.05)
    assert abs(np.mean(out)) < 0.1


def test_blur_and_jpeg(image):
    blurred = ph.apply(image, ph.PhotometricParams(1.0, (1.0, 1.0, 1.0), 1.0, 0.0, 0), np.random.default_rng(0))
    # Blur lowers the high-frequency energy but keeps the mean.
    assert np.abs(np.diff(blurred.astype(float), axis=1)).mean() < np.abs(np.diff(image.astype(float), axis=1)).mean()
    assert abs(blurred.mean() - image.mean()) < 1.0
    jp = ph.apply(image, ph.PhotometricParams(1.0, (1.0, 1.0, 1.0), 0.0, 0.0, 85), np.random.default_rng(0))
    assert np.array_equal(jp, ph.jpeg_roundtrip(image, 85)) and not np.array_equal(jp, image)
    with pytest.raises(ValueError, match="jpeg_quality"):
        ph.jpeg_roundtrip(image, 101)


def test_deterministic_per_rng(image):
    a, pa = ph.corrupt(image, np.random.default_rng(42))
    b, pb = ph.corrupt(image, np.random.default_rng(42))
    c, pc = ph.corrupt(image, np.random.default_rng(43))
    assert pa == pb and np.array_equal(a, b)
    assert pa != pc and not np.array_equal(a, c)
    assert a.shape == image.shape and a.dtype == np.uint8


def test_rejects_bad_image():
    with pytest.raises(ValueError, match="uint8"):
        ph.apply(np.zeros((4, 4), dtype=np.uint8), ph.sample_params(np.random.default_rng(0)), np.random.default_rng(0))
