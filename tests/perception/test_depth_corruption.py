"""The simulated depth backend's two corruption families (``DepthConfig.corruption``).

All on a small synthetic scene (no rendering): a table receding up the image, a wall,
a box and a half-cylinder standing on the table, one invalid pixel.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from imengine_core.errors import ImEngineError
from imengine_core.perception.alignment import align_depth, depth_edges
from imengine_core.perception.depth import DepthConfig, bleed_edges
from imengine_core.simulated.depth import SimulatedDepth, low_frequency_field, object_segments

REPO = Path(__file__).resolve().parents[2]


def _table(t):
    """Depth [m] of the table at image row fraction ``t``: a plane (inverse depth linear in the row)."""
    return 1.0 / (1.0 / 1.25 + (1.0 / 0.55 - 1.0 / 1.25) * (t - 0.25) / 0.75)


def synthetic_scene(h: int = 96, w: int = 128, textured: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(depth (h, w) float32 [m], image (h, w, 3) uint8)``; the box is flat grey in the image."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    t = yy / h
    d = np.where(t < 0.25, 1.6, _table(t))  # a wall behind the table
    box = (t > 0.35) & (t < 0.7) & (xx > 0.15 * w) & (xx < 0.4 * w)
    d = np.where(box, _table(0.7), d)  # a box's front face, standing on the table
    cx, r = 0.7 * w, 0.12 * w
    cyl = (np.abs(xx - cx) < r) & (t > 0.3) & (t < 0.8)
    d = np.where(cyl, _table(0.8) + 0.04 * (1 - np.sqrt(np.clip(1 - ((xx - cx) / r) ** 2, 0, 1))), d)
    d[0, 0] = 0.0  # one invalid pixel
    img = np.zeros((h, w, 3), np.uint8)
    if textured:
        img[:] = np.random.default_rng(123).integers(0, 255, (h, w, 3), dtype=np.uint8)
    else:
        img[..., 0] = (xx * 2).astype(np.uint8)
        img[..., 1] = 90
    img[box] = (200, 200, 200)
    return d.astype(np.float32), img


def old_affine_formula(image: np.ndarray, depth: np.ndarray, rng: np.random.Generator, c: DepthConfig) -> np.ndarray:
    """The simulated backend as it was before the second family (the benchmark definition)."""
    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    d = np.where(valid, d, d[valid].max())
    d = d * (1.0 + c.warp_amplitude * low_frequency_field(d.shape, c.warp_cells, rng))
    d = d + rng.normal(0.0, c.noise_std, size=d.shape).astype(np.float32)
    d = bleed_edges(d, c.bleed_px, c.edge_threshold)
    s = float(np.exp(rng.uniform(np.log(c.scale_range[0]), np.log(c.scale_range[1]))))
    b = float(rng.uniform(*c.shift_range))
    return (s * d + b).astype(np.float32)


# sha256 of the default backend's float32 output on synthetic_scene(), seeds 0 and 1, computed
# with the code before the nonlinear family was added.
DEFAULT_SHA256 = {
    0: "449845fac925d342854f68984b8b5243d88a30f6db40cd42db8928a8e89d97c1",
    1: "4c4ec8a9a904caaf2b6752a1a5e3a9a5c03ab141641c809e7666e8270fe207ad",
}


def _nonlinear(**kw) -> DepthConfig:
    return DepthConfig(corruption="nonlinear", **kw)


def _affine_fit_rms(x: np.ndarray, y: np.ndarray) -> float:
    A = np.stack([x, np.ones_like(x)], axis=1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(np.sqrt(np.mean((A @ coef - y) ** 2)))


def test_default_is_affine_and_bit_identical_to_the_old_formula():
    assert DepthConfig().corruption == "affine"
    d, img = synthetic_scene()
    for seed in range(3):
        new = SimulatedDepth().estimate(img, {"depth": d}, np.random.default_rng(seed))
        old = old_affine_formula(img, d, np.random.default_rng(seed), DepthConfig())
        assert new.dtype == np.float32 and np.array_equal(new, old)
        assert np.isfinite(new).all()
    for seed, digest in DEFAULT_SHA256.items():
        out = SimulatedDepth().estimate(img, {"depth": d}, np.random.default_rng(seed))
        assert hashlib.sha256(out.tobytes()).hexdigest() == digest


def test_object_segments_separate_objects_from_their_support():
    d, _ = synthetic_scene()
    c = DepthConfig()
    lab = object_segments(d, c.edge_threshold, c.object_crease, c.object_close_px, c.object_min_px)
    h, w = d.shape
    wall, table = lab[5, 5], lab[int(0.9 * h), w // 2]
    box, cyl = lab[int(0.5 * h), int(0.25 * w)], lab[int(0.55 * h), int(0.7 * w)]
    assert len({wall, box, cyl, table}) == 4  # the box and the cylinder touch the table without a depth step
    assert lab.min() == 0 and (np.bincount(lab.ravel()) >= c.object_min_px).all()


def test_nonlinear_is_monotone_in_true_depth_per_object():
    d, img = synthetic_scene()
    valid = d > 0
    # Without the spatial stages (warp, noise, bleeding, holes) the family is a monotone map per segment.
    est = SimulatedDepth(_nonlinear(warp_amplitude=0.0, noise_std=0.0, bleed_px=0, hole_fraction=0.0))
    for seed in range(4):
        out = est.estimate(img, {"depth": d}, np.random.default_rng(seed))
        lab = est.last_draws["labels"]
        assert est.last_draws["gamma"] != 1.0
        for k in np.unique(lab[valid]):
            m = valid & (lab == k)
            order = np.argsort(d[m], kind="stable")
            t, o = d[m][order].astype(np.float64), out[m][order].astype(np.float64)
            assert np.all(np.diff(o)[np.diff(t) > 1e-6] > 0), f"seed {seed} segment {k}"
    # With all stages the rank order within a segment of a wide depth range (the table) still follows it.
    est = SimulatedDepth(_nonlinear())

    def rank(v):
        return np.argsort(np.argsort(v)).astype(np.float64)

    for seed in range(4):
        out = est.estimate(img, {"depth": d}, np.random.default_rng(seed))
        lab = est.last_draws["labels"]
        m = valid & (lab == lab[int(0.9 * d.shape[0]), d.shape[1] // 2]) & np.isfinite(out)
        assert np.corrcoef(rank(d[m]), rank(out[m]))[0, 1] > 0.99


@pytest.mark.parametrize("fraction", [0.03, 0.1, 0.25])
def test_holes_at_the_configured_fraction(fraction):
    d, img = synthetic_scene(textured=True)
    valid = d > 0
    est = SimulatedDepth(_nonlinear(hole_fraction=fraction))
    out = est.estimate(img, {"depth": d}, np.random.default_rng(3))
    holes = ~np.isfinite(out)
    assert np.isnan(out[holes]).all()  # holes are NaN, the invalid-pixel convention of alignment.py
    assert not holes[~valid].any() and (out[valid & ~holes] != 0).all()
    assert abs(holes[valid].mean() - fraction) < 0.1 * fraction + 2.0 / valid.sum()
    assert np.array_equal(holes, est.last_draws["holes"])
    assert np.isfinite(SimulatedDepth(_nonlinear(hole_fraction=0.0)).estimate(
        img, {"depth": d}, np.random.default_rng(3))).all()


def test_holes_favour_low_texture_pixels():
    d, img = synthetic_scene(textured=True)
    flat = np.all(img == 200, axis=2)  # the box is flat grey, the rest random texture
    flat_inner = cv2.erode(flat.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    share = []
    for seed in range(4):
        out = SimulatedDepth(_nonlinear(hole_fraction=0.05)).estimate(img, {"depth": d}, np.random.default_rng(seed))
        share.append(np.isnan(out)[flat_inner].mean())
    blobs_only = [np.isnan(SimulatedDepth(_nonlinear(hole_fraction=0.05, hole_texture_weight=0.0)).estimate(
        img, {"depth": d}, np.random.default_rng(seed)))[flat_inner].mean() for seed in range(4)]
    assert np.mean(share) > 3 * 0.05 and np.mean(share) > np.mean(blobs_only)


def test_nonlinear_is_not_affine():
    d, img = synthetic_scene()
    valid = (d > 0) & ~depth_edges(d, 0.02, band_px=4)  # off the bands the edge bleeding blurs
    rms = {}
    for fam in ("affine", "nonlinear"):
        # The warp is spatial (neither family is affine with it); compare the families' form without it.
        est = SimulatedDepth(DepthConfig(corruption=fam, warp_amplitude=0.0))
        r = []
        for seed in range(4):
            out = est.estimate(img, {"depth": d}, np.random.default_rng(seed))
            ok = valid & np.isfinite(out)
            s, _ = est.last_affine
            r.append(_affine_fit_rms(d[ok].astype(np.float64), out[ok].astype(np.float64)) / s)
        rms[fam] = np.array(r)
    # Affine family: noise and edge bleeding only (a few mm). Nonlinear: the curve and the object biases.
    assert rms["affine"].max() < 0.006
    assert (rms["nonlinear"] > 2.5 * rms["affine"]).all(), rms


def test_nonlinear_is_seeded_and_deterministic():
    d, img = synthetic_scene(textured=True)
    a = SimulatedDepth(_nonlinear()).estimate(img, {"depth": d}, np.random.default_rng(11))
    b = SimulatedDepth(_nonlinear()).estimate(img, {"depth": d}, np.random.default_rng(11))
    c = SimulatedDepth(_nonlinear()).estimate(img, {"depth": d}, np.random.default_rng(12))
    assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(a, c, equal_nan=True)
    assert not np.array_equal(np.isnan(a), np.isnan(c))


def test_alignment_ignores_holes():
    # Curve and biases off: the family is then affine with holes; the anchor fit must recover it.
    d, img = synthetic_scene(textured=True)
    est = SimulatedDepth(_nonlinear(gamma_range=(1.0, 1.0), disparity_shift_range=(0.0, 0.0), object_bias=0.0,
                                    warp_amplitude=0.0, hole_fraction=0.2))
    out = est.estimate(img, {"depth": d}, np.random.default_rng(2))
    s, b = est.last_affine
    h, w = d.shape
    region = est.last_draws["labels"] == est.last_draws["labels"][int(0.9 * h), w // 2]  # the table
    region &= ~depth_edges(d, 0.02, band_px=4)
    assert 0.1 < np.isnan(out[region]).mean() < 0.3
    res = align_depth(out, d, region)
    assert res.accepted and abs(res.alpha * s - 1.0) < 0.01 and abs(res.beta + b / s) < 0.005


@pytest.mark.parametrize("text, field", [
    ("corruption: cubic\n", "corruption"),
    ("corruption: nonlinear\nhole_fraction: 0.9\n", "hole_fraction"),
    ("corruption: nonlinear\ngamma_range: [0.8, 1.2]\n", "gamma_range"),
    ("corruption: nonlinear\ndisparity_shift_range: [0.2, 0.1]\n", "disparity_shift_range"),
    ("corruption: nonlinear\nobject_bias: -0.01\n", "object_bias"),
    ("corruption: nonlinear\nobject_crease: 0\n", "object_crease"),
    ("corruption: nonlinear\nhole_cells: 0\n", "hole_cells"),
    ("corruption: nonlinear\nhole_fraktion: 0.1\n", "hole_fraktion"),
])
def test_config_validation_names_the_bad_field(tmp_path, text, field):
    p = tmp_path / "d.yaml"
    p.write_text(text)
    with pytest.raises(ImEngineError, match=f"field '{field}'"):
        DepthConfig.from_yaml(p)


def test_shipped_nonlinear_config():
    c = DepthConfig.from_yaml(REPO / "assets/configs/depth_nonlinear.yaml")
    assert c.corruption == "nonlinear" and c == DepthConfig(corruption="nonlinear")
