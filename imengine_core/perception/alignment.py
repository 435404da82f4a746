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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from scipy.optimize import least_squares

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
    n = int(len(x))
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
        residual_median: median |aligned − rendered| over the anchor interior [m].
        inlier_ratio: fraction of the anchor interior within the inlier threshold [-].
        n_pixels: anchor interior pixels judged.
        n_static: pixels the field was fitted on.
        method: ``field``.
        accepted: verdict.
        reason: ``None`` when accepted, else ``anchor_changed`` or ``anchor_not_visible``.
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
) -> FieldAlignmentResult:
    """Fits ``D_mono ≈ g(u)·D_render + b`` on the unchanged scene and judges the anchor.

    Deviation from the paper (an affine fit on the anchor alone): a monocular depth
    map errs by a low-frequency, spatially varying scale, which one affine map over a
    large anchor cannot absorb, and an anchor seen at nearly one depth (a wall rack)
    leaves scale and shift degenerate. The simulator knows the depth of the whole
    static scene (table, wall, anchor), so the field is fitted on every pixel that the
    edit left unchanged, with a Tukey-weighted IRLS; the anchor is then judged
    on its own residuals (its interior, away from depth edges where monocular depth
    bleeds), so a moved or altered anchor still rejects the scene.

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
    interior = am & valid & ~edges
    if interior.sum() < min_pixels:  # thin anchors: judge all their pixels
        interior = am & valid
    n_anchor = int(interior.sum())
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
    iy, ix = np.nonzero(interior)
    g = control_grid_basis_at(d_mono.shape, cells, iy, ix) @ coef[:K]
    ok_g = g > 1e-6
    if not ok_g.all():
        return FieldAlignmentResult(coef[:K], float(coef[K]), cells, np.inf, np.inf, 0.0, n_anchor, int(fit.sum()),
                                    "field", False, "anchor_changed")
    res = (d_mono[interior] - coef[K]) / g - d_render[interior]
    inl = np.abs(res) < inlier_threshold
    ratio = float(inl.mean())
    rms = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else np.inf
    med = float(np.median(np.abs(res)))
    ok = ratio >= min_inlier_ratio and med <= max_residual
    return FieldAlignmentResult(coef[:K], float(coef[K]), cells, rms, med, ratio, n_anchor, int(fit.sum()), "field",
                                ok, None if ok else "anchor_changed")
