"""Anchor depth alignment: map monocular depth into the simulator's metric frame.

The alignment region ``Ω_a`` is the anchor's mask rendered in ``s0`` minus the
edited foreground (the moved target, or the inserted hand): the visible,
unchanged anchor. On it we solve ``D_render ≈ α·D_mono + β``:

* ``lstsq``: the paper's least squares ``argmin Σ (α D_est + β − D_0)²``;
* ``huber``: the same with a Huber loss (``scipy.optimize.least_squares``);
* ``ransac`` (default): two-pixel RANSAC consensus, then least squares on the inliers.

The result carries the residual and the inlier ratio, and a verdict: an anchor
the edit moved or altered no longer agrees with its rendered depth, so too few
inliers or too large a residual rejects the scene with reason ``anchor_changed``.
The smooth-field alignment judges the anchor with ``judge_anchor``: against the
rendered depth as the monocular model sees it (silhouettes blurred), tolerant of
a foreground standing in front of the anchor, and strict about an anchor that is
no longer there (the scene behind it shows through).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from scipy.optimize import least_squares

from .depth import DepthConfig, bleed_edges

Method = Literal["ransac", "huber", "lstsq"]


@dataclass(frozen=True)
class AlignmentResult:
    """Affine depth alignment on the visible anchor.

    Attributes:
        alpha: scale [-] in ``D = α·D_mono + β``.
        beta: shift [m].
        residual_rms: RMS of ``α D_mono + β − D_render`` over the inliers [m].
        residual_median: median absolute residual over all of ``Ω_a`` [m].
        inlier_ratio: fraction of ``Ω_a`` within ``inlier_threshold`` [-].
        n_pixels: size of ``Ω_a``.
        method: estimator used.
        accepted: verdict.
        reason: ``None`` when accepted, else ``anchor_changed`` or ``anchor_not_visible``.
    """

    alpha: float
    beta: float
    residual_rms: float
    residual_median: float
    inlier_ratio: float
    n_pixels: int
    method: str
    accepted: bool
    reason: str | None = None

    def apply(self, d_mono: np.ndarray) -> np.ndarray:
        """Aligned metric depth ``(H, W)`` [m]."""
        return (self.alpha * np.asarray(d_mono, dtype=np.float64) + self.beta).astype(np.float32)

    def to_dict(self) -> dict:
        return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in self.__dict__.items()}


def visible_anchor_mask(anchor_mask_s0: np.ndarray, foreground_mask: np.ndarray, margin_px: int = 3) -> np.ndarray:
    """``Ω_a``: the rendered anchor mask minus the (dilated) edited foreground, eroded at its border.

    Args:
        anchor_mask_s0: ``(H, W)`` bool, the anchor's pixels in the original render.
        foreground_mask: ``(H, W)`` bool, pixels of the moved target or inserted hand in the edit.
        margin_px: pixels dropped next to the foreground and at the anchor's silhouette,
            where monocular depth bleeds across the discontinuity.
    """
    a = np.asarray(anchor_mask_s0, dtype=bool)
    f = np.asarray(foreground_mask, dtype=bool)
    if a.shape != f.shape:
        raise ValueError(f"anchor mask {a.shape} and foreground mask {f.shape} differ in shape")
    if margin_px > 0:
        k = np.ones((2 * margin_px + 1,) * 2, np.uint8)
        f = cv2.dilate(f.astype(np.uint8), k).astype(bool)
        a = cv2.erode(a.astype(np.uint8), k).astype(bool)
    return a & ~f


def _lstsq(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    A = np.stack([x, np.ones_like(x)], axis=1)
    (alpha, beta), *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(alpha), float(beta)


def _ransac(x: np.ndarray, y: np.ndarray, thr: float, iters: int, rng: np.random.Generator) -> tuple[float, float]:
    n = len(x)
    i = rng.integers(0, n, size=(iters, 2))
    x0, x1, y0, y1 = x[i[:, 0]], x[i[:, 1]], y[i[:, 0]], y[i[:, 1]]
    ok = np.abs(x1 - x0) > 1e-9
    if not ok.any():
        return _lstsq(x, y)
    a = (y1[ok] - y0[ok]) / (x1[ok] - x0[ok])
    b = y0[ok] - a * x0[ok]
    keep = a > 0  # depth ordering is preserved by a valid alignment
    if keep.any():
        a, b = a[keep], b[keep]
    # Score on a subsample to keep the cost O(iters * 2000).
    sub = rng.choice(n, size=min(n, 2000), replace=False)
    counts = (np.abs(a[:, None] * x[sub][None] + b[:, None] - y[sub][None]) < thr).sum(axis=1)
    k = int(np.argmax(counts))
    alpha, beta = float(a[k]), float(b[k])
    for _ in range(3):  # refit on the consensus set
        inl = np.abs(alpha * x + beta - y) < thr
        if inl.sum() < 2:
            break
        alpha, beta = _lstsq(x[inl], y[inl])
    return alpha, beta


def align_depth(
    d_mono: np.ndarray,
    d_render: np.ndarray,
    mask: np.ndarray,
    method: Method = "ransac",
    inlier_threshold: float = 0.01,
    min_inlier_ratio: float = 0.6,
    max_residual: float = 0.008,
    min_pixels: int = 50,
    ransac_iters: int = 300,
    seed: int = 0,
) -> AlignmentResult:
    """Solves ``D_render ≈ α·D_mono + β`` on ``mask`` and judges whether the anchor is unchanged.

    Args:
        d_mono: ``(H, W)`` monocular depth of the edited image [affine-ambiguous].
        d_render: ``(H, W)`` renderer depth of ``s0`` [m].
        mask: ``(H, W)`` bool ``Ω_a`` (``visible_anchor_mask``).
        method: ``ransac`` (default), ``huber`` or ``lstsq``.
        inlier_threshold: |residual| [m] counted as agreeing (also the Huber scale).
        min_inlier_ratio: below this the anchor is judged changed.
        max_residual: inlier RMS [m] above this judges the anchor changed.
        min_pixels: fewer visible anchor pixels rejects with ``anchor_not_visible``.
        ransac_iters: RANSAC hypotheses.
        seed: RANSAC random seed.
    """
    d_mono = np.asarray(d_mono, dtype=np.float64)
    d_render = np.asarray(d_render, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    if not (d_mono.shape == d_render.shape == m.shape):
        raise ValueError(f"shapes differ: d_mono {d_mono.shape}, d_render {d_render.shape}, mask {m.shape}")
    m &= np.isfinite(d_mono) & np.isfinite(d_render) & (d_render > 0)
    x, y = d_mono[m], d_render[m]
    n = len(x)
    if n < min_pixels:
        return AlignmentResult(np.nan, np.nan, np.inf, np.inf, 0.0, n, method, False, "anchor_not_visible")
    if method == "lstsq":
        alpha, beta = _lstsq(x, y)
    elif method == "ransac":
        alpha, beta = _ransac(x, y, inlier_threshold, ransac_iters, np.random.default_rng(seed))
    elif method == "huber":
        a0, b0 = _lstsq(x, y)
        sol = least_squares(
            lambda p: p[0] * x + p[1] - y, x0=[a0, b0], loss="huber", f_scale=inlier_threshold, method="trf"
        )
        alpha, beta = float(sol.x[0]), float(sol.x[1])
    else:
        raise ValueError(f"unknown alignment method '{method}'; use ransac, huber or lstsq")
    r = alpha * x + beta - y
    inl = np.abs(r) < inlier_threshold
    ratio = float(inl.mean())
    rms = float(np.sqrt(np.mean(r[inl] ** 2))) if inl.any() else np.inf
    ok = ratio >= min_inlier_ratio and rms <= max_residual and alpha > 0
    return AlignmentResult(
        alpha, beta, rms, float(np.median(np.abs(r))), ratio, n, method, ok, None if ok else "anchor_changed"
    )


# ----------------------------------------------------------------------------- smooth-field alignment


def control_grid_axes(shape: tuple[int, int], cells: int) -> tuple[np.ndarray, np.ndarray]:
    """1-D bicubic interpolation weights ``(n, H)`` and ``(n, W)`` of an ``n = cells + 1`` control grid.

    Bicubic upsampling (``cv2.resize``, ``INTER_CUBIC``) is separable, so the field of a
    control grid ``C (n, n)`` is ``wy.T @ C @ wx``, and the basis function of node
    ``(i, j)`` at pixel ``(y, x)`` is ``wy[i, y] · wx[j, x]``; the weights sum to one.
    """
    h, w = shape
    n = cells + 1
    eye = np.eye(n, dtype=np.float32)
    wx = cv2.resize(eye, (w, n), interpolation=cv2.INTER_CUBIC)
    wy = cv2.resize(eye, (h, n), interpolation=cv2.INTER_CUBIC)
    return wy.astype(np.float64), wx.astype(np.float64)


def control_grid_basis_at(shape: tuple[int, int], cells: int, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """``(N, (cells+1)²)`` basis of smooth fields at pixels ``(ys, xs)`` (see ``control_grid_axes``)."""
    wy, wx = control_grid_axes(shape, cells)
    return (wy[:, ys].T[:, :, None] * wx[:, xs].T[:, None, :]).reshape(len(ys), -1)


def control_grid_field(shape: tuple[int, int], cells: int, coef: np.ndarray) -> np.ndarray:
    """``(H, W)`` field of control-grid values ``coef`` (``(cells+1)²``)."""
    wy, wx = control_grid_axes(shape, cells)
    n = cells + 1
    return wy.T @ np.asarray(coef, np.float64).reshape(n, n) @ wx


@dataclass(frozen=True)
class FieldAlignmentResult:
    """Depth alignment with a spatially varying scale: ``D_mono ≈ g(u)·D_render + b``.

    ``g`` is a smooth field on a coarse control grid (``control_grid_field``), ``b`` a
    constant; the aligned depth is ``(D_mono − b) / g(u)``.

    Attributes:
        coef: ``(K,)`` control-grid values of ``g``.
        shift: ``b`` [mono units].
        cells: control-grid cells per image side.
        residual_rms: RMS of aligned − rendered depth over the anchor inliers [m].
        residual_median: median |residual| over the judged anchor pixels [m] (``judge_anchor``).
        inlier_ratio: fraction of the judged anchor pixels within the inlier threshold [-].
        n_pixels: anchor pixels with valid depth.
        n_static: pixels the field was fitted on.
        method: ``field``.
        accepted: verdict.
        reason: ``None`` when accepted, else ``anchor_changed`` or ``anchor_not_visible``.
        occluded_ratio: fraction of ``Ω_a`` seen well in front of the anchor (dropped from the verdict) [-].
        vanished_ratio: fraction of the judged pixels seen behind the anchor (the anchor is not there) [-].
    """

    coef: np.ndarray
    shift: float
    cells: int
    residual_rms: float
    residual_median: float
    inlier_ratio: float
    n_pixels: int
    n_static: int
    method: str
    accepted: bool
    reason: str | None = None
    occluded_ratio: float = 0.0
    vanished_ratio: float = 0.0

    def apply(self, d_mono: np.ndarray) -> np.ndarray:
        """Aligned metric depth ``(H, W)`` float32 [m]."""
        d = np.asarray(d_mono, dtype=np.float64)
        g = control_grid_field(d.shape, self.cells, self.coef)
        return ((d - self.shift) / np.maximum(g, 1e-6)).astype(np.float32)

    def to_dict(self) -> dict:
        d = {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in self.__dict__.items()}
        d["coef"] = np.asarray(self.coef).tolist()
        return d


def depth_edges(depth: np.ndarray, threshold: float = 0.01, band_px: int = 4) -> np.ndarray:
    """``(H, W)`` bool band of ``band_px`` around depth discontinuities (3x3 range above ``threshold`` [m])."""
    d = np.asarray(depth, np.float32)
    k3 = np.ones((3, 3), np.uint8)
    e = (cv2.dilate(d, k3) - cv2.erode(d, k3)) > threshold
    return cv2.dilate(e.astype(np.uint8), np.ones((2 * band_px + 1,) * 2, np.uint8)).astype(bool)


@dataclass(frozen=True)
class AnchorVerdict:
    """Whether the visible anchor still agrees with its rendered depth.

    Attributes:
        accepted: verdict.
        reason: ``None`` when accepted, else ``anchor_changed`` or ``anchor_not_visible``.
        inlier_ratio: fraction of the judged pixels within the inlier threshold [-].
        residual_rms: RMS residual over the judged inliers [m].
        residual_median: median |residual| over the judged pixels [m].
        n_pixels: pixels of ``Ω_a`` with valid depth.
        n_judged: pixels judged (``Ω_a`` less the occluded ones).
        occluded_ratio: fraction of ``Ω_a`` seen more than the occlusion margin in front of the anchor [-].
        vanished_ratio: fraction of ``Ω_a`` seen more than the inlier threshold behind the anchor [-].
    """

    accepted: bool
    reason: str | None
    inlier_ratio: float
    residual_rms: float
    residual_median: float
    n_pixels: int
    n_judged: int
    occluded_ratio: float
    vanished_ratio: float


def silhouette_blurred_depth(d_render: np.ndarray, mask: np.ndarray, blur_px: int, edge_threshold: float) -> np.ndarray:
    """The rendered depth as a monocular model sees it: blurred across silhouettes, ``(H, W)`` [m].

    Monocular depth networks smear depth across discontinuities; ``bleed_edges`` models
    that (a Gaussian in a band of ``blur_px`` around them). It is applied in a crop
    around ``mask`` (the pixels to be judged) with a margin wider than the kernel, so
    the values on ``mask`` equal those of the full image.

    Args:
        d_render: ``(H, W)`` renderer depth [m], finite where valid.
        mask: ``(H, W)`` bool pixels where the blurred depth is needed.
        blur_px: half-width [px] of the blurred band (0 returns ``d_render``).
        edge_threshold: 3x3 depth range [m] that counts as a discontinuity.
    """
    d = np.asarray(d_render, np.float32)
    out = d.copy()
    if blur_px <= 0 or not np.any(mask):
        return out
    ys, xs = np.nonzero(mask)
    pad = 2 * blur_px + 4 * int(np.ceil(max(blur_px / 1.5, 0.5))) + 4  # band + Gaussian support + 3x3 window
    y0, y1 = max(0, ys.min() - pad), min(d.shape[0], ys.max() + pad + 1)
    x0, x1 = max(0, xs.min() - pad), min(d.shape[1], xs.max() + pad + 1)
    crop = d[y0:y1, x0:x1]
    crop = np.where(np.isfinite(crop), crop,
                    float(np.nanmax(crop[np.isfinite(crop)])) if np.isfinite(crop).any() else 0.0)
    out[y0:y1, x0:x1] = bleed_edges(crop.astype(np.float32), blur_px, edge_threshold)
    return out


def judge_anchor(
    aligned: np.ndarray,
    d_render: np.ndarray,
    mask: np.ndarray,
    inlier_threshold: float = 0.01,
    min_inlier_ratio: float = 0.6,
    max_residual: float = 0.006,
    blur_px: int = DepthConfig().bleed_px,
    blur_edge_threshold: float = DepthConfig().edge_threshold,
    occlusion_margin: float = 0.03,
    max_occluded_ratio: float = 0.3,
    max_vanished_ratio: float = 0.03,
    min_pixels: int = 50,
) -> AnchorVerdict:
    """Judges whether the visible anchor ``Ω_a`` is unchanged, from aligned metric depth.

    Each pixel's residual is taken to the nearer of two predictions of the anchor's
    depth: the sharp render, and the render blurred across silhouettes as monocular
    depth is (``silhouette_blurred_depth``). A thin anchor (wine-rack bars, dish-rack
    wires) is silhouette edge at almost every pixel, and there the blurred depth reads
    part way to the background; against the sharp render alone an unchanged thin
    anchor looked changed, and judging only pixels away from edges left none.

    The residual's sign separates two things an unchanged anchor can and cannot do:

    * nearer than the anchor by more than ``occlusion_margin``: something stands in front
      of it, the edited foreground where its mask misses part of it (a plate's rim
      inside a rack whose colour the segmentation did not take). Such pixels are dropped
      from the verdict, as long as they cover at most ``max_occluded_ratio`` of ``Ω_a``.
    * farther than the anchor by more than ``inlier_threshold``: the scene behind shows
      through where the anchor was. No occluder does that, so more than
      ``max_vanished_ratio`` of ``Ω_a`` judges the anchor changed, however many pixels
      still agree (an anchor slid within its own plane keeps most of its depth).

    Args:
        aligned: ``(H, W)`` aligned metric depth of the edited image [m].
        d_render: ``(H, W)`` renderer depth of ``s0`` [m].
        mask: ``(H, W)`` bool ``Ω_a``.
        inlier_threshold: |residual| [m] counted as agreeing.
        min_inlier_ratio: fewer judged inliers judges the anchor changed.
        max_residual: median judged |residual| [m] above this judges the anchor changed.
        blur_px: silhouette blur half-width [px] of the depth model (default: the simulated backend's).
        blur_edge_threshold: depth step [m] the depth model blurs across.
        occlusion_margin: a pixel this much nearer [m] than both predictions is occluded.
        max_occluded_ratio: more occluded pixels judges the anchor changed.
        max_vanished_ratio: more pixels behind the anchor judges it changed.
        min_pixels: fewer valid pixels rejects with ``anchor_not_visible``.
    """
    a = np.asarray(aligned, np.float64)
    d = np.asarray(d_render, np.float64)
    m = np.asarray(mask, bool)
    if not (a.shape == d.shape == m.shape):
        raise ValueError(f"shapes differ: aligned {a.shape}, d_render {d.shape}, mask {m.shape}")
    m = m & np.isfinite(a) & np.isfinite(d) & (d > 0)
    n = int(m.sum())
    if n < min_pixels:
        return AnchorVerdict(False, "anchor_not_visible", 0.0, np.inf, np.inf, n, 0, 0.0, 0.0)
    blurred = silhouette_blurred_depth(d, m, blur_px, blur_edge_threshold).astype(np.float64)
    r_sharp = a[m] - d[m]
    r_blur = a[m] - blurred[m]
    r = np.where(np.abs(r_sharp) <= np.abs(r_blur), r_sharp, r_blur)
    occluded = r < -occlusion_margin
    judged = r[~occluded]
    occ_ratio = float(occluded.mean())
    van_ratio = float((r > inlier_threshold).mean())
    if len(judged) < min_pixels:
        return AnchorVerdict(False, "anchor_changed", 0.0, np.inf, np.inf, n, len(judged), occ_ratio, van_ratio)
    inl = np.abs(judged) < inlier_threshold
    ratio = float(inl.mean())
    rms = float(np.sqrt(np.mean(judged[inl] ** 2))) if inl.any() else np.inf
    med = float(np.median(np.abs(judged)))
    ok = (ratio >= min_inlier_ratio and med <= max_residual and occ_ratio <= max_occluded_ratio
          and van_ratio <= max_vanished_ratio)
    return AnchorVerdict(ok, None if ok else "anchor_changed", ratio, rms, med, n, len(judged), occ_ratio,
                         van_ratio)


def align_depth_field(
    d_mono: np.ndarray,
    d_render: np.ndarray,
    static_mask: np.ndarray,
    anchor_mask: np.ndarray,
    cells: int = 5,
    stride: int = 4,
    inlier_threshold: float = 0.01,
    min_inlier_ratio: float = 0.6,
    max_residual: float = 0.006,
    min_pixels: int = 50,
    irls_iters: int = 8,
    blur_px: int = DepthConfig().bleed_px,
    occlusion_margin: float = 0.03,
    max_occluded_ratio: float = 0.3,
    max_vanished_ratio: float = 0.03,
) -> FieldAlignmentResult:
    """Fits ``D_mono ≈ g(u)·D_render + b`` on the unchanged scene and judges the anchor.

    Deviation from the paper (an affine fit on the anchor alone): a monocular depth
    map errs by a low-frequency, spatially varying scale, which one affine map over a
    large anchor cannot absorb, and an anchor seen at nearly one depth (a wall rack)
    leaves scale and shift degenerate. The simulator knows the depth of the whole
    static scene (table, wall, anchor), so the field is fitted on every pixel that the
    edit left unchanged, with a Tukey-weighted IRLS; the anchor is then judged on its
    own pixels by ``judge_anchor`` (silhouette-blur aware, occluder tolerant, strict
    about an anchor no longer there), so a moved or altered anchor still rejects the scene.

    Args:
        d_mono: ``(H, W)`` monocular depth of the edited image [affine-ambiguous].
        d_render: ``(H, W)`` renderer depth of ``s0`` [m].
        static_mask: ``(H, W)`` bool pixels believed unchanged by the edit (fit region).
        anchor_mask: ``(H, W)`` bool visible anchor ``Ω_a`` (verdict region).
        cells: control-grid cells per side of the scale field ``g``.
        stride: fit on every ``stride``-th pixel in each direction.
        inlier_threshold: |aligned − rendered| [m] counted as agreeing on the anchor.
        min_inlier_ratio: fewer anchor inliers judges the anchor changed.
        max_residual: median anchor |residual| [m] above this judges the anchor changed.
        min_pixels: fewer judged anchor pixels rejects with ``anchor_not_visible``.
        irls_iters: reweighting rounds.
        blur_px: silhouette blur half-width [px] of the depth model (``judge_anchor``).
        occlusion_margin: nearer than the anchor by this much [m] counts as occluded (``judge_anchor``).
        max_occluded_ratio: more occluded anchor pixels judges the anchor changed.
        max_vanished_ratio: more anchor pixels seen behind the anchor judges it changed.
    """
    d_mono = np.asarray(d_mono, dtype=np.float64)
    d_render = np.asarray(d_render, dtype=np.float64)
    sm = np.asarray(static_mask, bool)
    am = np.asarray(anchor_mask, bool)
    if not (d_mono.shape == d_render.shape == sm.shape == am.shape):
        raise ValueError(f"shapes differ: d_mono {d_mono.shape}, d_render {d_render.shape}, "
                         f"static_mask {sm.shape}, anchor_mask {am.shape}")
    valid = np.isfinite(d_mono) & np.isfinite(d_render) & (d_render > 0)
    edges = depth_edges(d_render)
    judged = am & valid
    n_anchor = int(judged.sum())
    K = (cells + 1) ** 2
    if n_anchor < min_pixels:
        return FieldAlignmentResult(np.ones(K), 0.0, cells, np.inf, np.inf, 0.0, n_anchor, 0, "field", False,
                                    "anchor_not_visible")
    sub = np.zeros_like(sm)
    sub[::stride, ::stride] = True
    fit = sm & valid & ~edges & sub
    if fit.sum() < 10 * K:
        fit = (sm | am) & valid & sub
    fy, fx = np.nonzero(fit)
    y, x = d_mono[fit], d_render[fit]
    A = np.concatenate([control_grid_basis_at(d_mono.shape, cells, fy, fx) * x[:, None], np.ones((len(x), 1))], axis=1)
    w = np.ones(len(x))
    coef = np.zeros(K + 1)
    for _ in range(irls_iters):
        # Weighted normal equations (K + 1 unknowns): far cheaper than an SVD of the tall system.
        Aw = A * w[:, None]
        N = A.T @ Aw + 1e-9 * np.eye(K + 1)
        coef = np.linalg.solve(N, Aw.T @ y)
        r = A @ coef - y
        k = 4.685 * max(1.4826 * float(np.median(np.abs(r[w > 0]))), 1e-6)
        w = np.where(np.abs(r) < k, (1.0 - (r / k) ** 2) ** 2, 0.0)
    iy, ix = np.nonzero(judged)
    g = control_grid_basis_at(d_mono.shape, cells, iy, ix) @ coef[:K]
    if not (g > 1e-6).all():
        return FieldAlignmentResult(coef[:K], float(coef[K]), cells, np.inf, np.inf, 0.0, n_anchor, int(fit.sum()),
                                    "field", False, "anchor_changed")
    aligned = np.full(d_mono.shape, np.nan)
    aligned[iy, ix] = (d_mono[iy, ix] - coef[K]) / g
    v = judge_anchor(aligned, d_render, judged, inlier_threshold=inlier_threshold, min_inlier_ratio=min_inlier_ratio,
                     max_residual=max_residual, blur_px=blur_px, occlusion_margin=occlusion_margin,
                     max_occluded_ratio=max_occluded_ratio, max_vanished_ratio=max_vanished_ratio,
                     min_pixels=min_pixels)
    return FieldAlignmentResult(coef[:K], float(coef[K]), cells, v.residual_rms, v.residual_median, v.inlier_ratio,
                                v.n_pixels, int(fit.sum()), "field", v.accepted, v.reason, v.occluded_ratio,
                                v.vanished_ratio)
