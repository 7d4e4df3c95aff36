"""Photometric invariance across views, the light field's noise, per-sample weights, bad views.

The matching costs (Eq. 6-11) compare intensities of the centre view with those of every other
view; a view's gain that varies smoothly across it (vignetting that moves with the view, an
imperfect devignetting, per-view exposure and white balance) moves the minimum.  This module
removes such gains *before* the costs, so the costs keep the paper's form.

Flat-fielding with parallax in mind (:func:`flat_field`)
    Each view is first brought roughly into register with the centre view by the smooth map of
    the coarse sweep (:mod:`depth.estimation.coarse`), so that its low-pass and the centre's
    low-pass see the same skin even where the disparity is several pixels (a low-pass ratio
    taken without alignment eats real structure).  The per-channel log ratio of the two
    low-passes (Gaussian, ``sigma_px``) is then, by ``mode``:

    * ``"poly"`` (default): fitted by a polynomial in (x, y) of total degree ``poly_degree``
      (the pipeline's default a quartic, fitted twice: ``depth.pipeline.flat_field_options``;
      this function's own default the quadratic once), weighted by the samples' validity and
      robustly re-weighted (Tukey) so highlights and shadows do not bend it - a gain field
      cannot carry structure finer than a large fraction of the view;
    * ``"lowpass"``: used as it is (the ratio of the aligned low-passes);
    * ``"lowpass_naive"``: the ratio of low-passes without alignment (the naive form);
    * ``"gain"``: one gain per view and channel (ratio of the aligned means).

    The view is divided by the field.  ``depth.bench.photometric`` measures the modes.
Noise (:func:`noise_sigma`)
    Immerkær's Laplacian-difference operator, with the median absolute value instead of the
    mean (robust to texture edges): σ of each colour channel of the centre view and of the
    corner views, the median taken.  The truncations τ1, τ2 of Eq. 7, 8 and 10 are set from it
    (``depth.pipeline``).
View weights (:func:`view_noise_weights`)
    After flat-fielding, a dark view (vignetted corner, under-exposed) carries the same signal
    as the centre with more noise (its noise was amplified by the correction, or by the
    decoder's devignetting).  Each view's terms are weighted by ``(σ_centre / σ_view)²``
    (capped at 1, and 1 above 0.9, the scatter of the estimate), σ measured on the corrected
    view: the inverse-variance weighting of a mean.
Sample weights (:func:`saturation_weights`, :func:`sample_weights`)
    Per pixel and view, in [0, 1], in the centre view's frame (fixed over the labels): 0 where
    the view is saturated (any channel at full scale, dilated by one pixel for demosaicing) or
    black; down-weighted where the view (aligned with the coarse map) is brighter than the
    median of all views there by more than the noise and a margin - a view-dependent highlight
    that the other views do not see.
    Shadows cast by the light are on the skin and move with it, so they are matched like
    texture; only their black cores lose weight.
Bad views (:func:`bad_views`)
    Views saturated or black over most of their area, or whose brightness cannot be matched
    to the centre view (the gain fit leaves a large residual, or the gain is absurd).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import math

import cv2
import numpy as np

from depth.estimation.channels import channel_max, channel_mean
from depth.lightfield.strips import run_strips

__all__ = ["FLAT_FIELD_MODES", "FlatField", "flat_field", "noise_sigma", "view_noise_weights", "saturation_weights",
           "sample_weights",
           "align_to_centre",
           "bad_views"]

FLAT_FIELD_MODES = ("none", "gain", "lowpass", "lowpass_naive", "poly")
#: A sample at or above this share of full scale in any channel is saturated.
SATURATION_LEVEL = 0.985
#: A sample whose brightest channel is at or below this is black.
BLACK_LEVEL = 0.01


@dataclass
class FlatField:
    """Result of :func:`flat_field`: corrected views, and per view the fit's evidence."""

    views: np.ndarray  # (U, V, H, W, 3) float32
    log_gain_rms: dict[tuple[int, int], float] = field(default_factory=dict)  # size of the correction
    residual_rms: dict[tuple[int, int], float] = field(default_factory=dict)  # log-ratio left after the fit
    mean_gain: dict[tuple[int, int], float] = field(default_factory=dict)


def noise_sigma(views: np.ndarray) -> float:
    """Noise standard deviation (intensity units) of a light field's views (module docstring)."""
    u_n, v_n = views.shape[:2]
    picks = {(u_n // 2, v_n // 2), (0, 0), (0, v_n - 1), (u_n - 1, 0), (u_n - 1, v_n - 1)}
    return float(np.median([_view_sigma(views[a, b]) for a, b in sorted(picks)]))


#: Immerkær's noise-estimation kernel (a difference of two Laplacians; 1996).
_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
#: The kernel's gain on white noise (6) times the median absolute deviation of a unit Gaussian:
#: the median of :func:`immerkaer_response` over a region, divided by it, is the region's noise σ.
IMMERKAER_MAD = 0.6745 * 6.0
#: The quantisation noise of 8-bit data (1/255/sqrt(12)): the smallest noise σ the pipeline assumes.
QUANTISATION_SIGMA = 1.0 / (255.0 * math.sqrt(12.0))


def immerkaer_response(plane: np.ndarray) -> np.ndarray:
    """|Immerkær kernel * plane| of an (H, W) plane, float32, reflected borders (see :data:`IMMERKAER_MAD`)."""
    return np.abs(cv2.filter2D(np.ascontiguousarray(plane, dtype=np.float32), cv2.CV_32F, _IMMERKAER,
                               borderType=cv2.BORDER_REFLECT))


def _view_sigma(view: np.ndarray) -> float:
    """Noise σ of one view (median over its channels), as :func:`noise_sigma`."""
    view = np.asarray(view, np.float32)
    planes = [view[..., k] for k in range(view.shape[-1])] if view.ndim == 3 else [view]
    return float(np.median([float(np.median(immerkaer_response(p)[1:-1, 1:-1])) / IMMERKAER_MAD for p in planes]))


def view_noise_weights(views: np.ndarray, offsets: list[tuple[int, int]]) -> dict[tuple[int, int], float]:
    """``{(du, dv): min(1, (σ_centre / σ_view)²)}`` of flat-fielded views (module docstring)."""
    u_n, v_n = views.shape[:2]
    uc, vc = u_n // 2, v_n // 2
    ref = max(_view_sigma(views[uc, vc]), 1e-6)
    weights = {}
    for du, dv in offsets:
        w = min(1.0, (ref / max(_view_sigma(views[uc + du, vc + dv]), 1e-6)) ** 2)
        weights[(du, dv)] = 1.0 if w > 0.9 else w  # within the estimate's own scatter: equal views stay equal
    return weights


def align_to_centre(image: np.ndarray, disparity: np.ndarray, du: int, dv: int,
                    grid: tuple[np.ndarray, np.ndarray] | None = None, inverse: bool = False) -> np.ndarray:
    """Sample view (du, dv) at ``p - d(p) (du, dv)``: the view in the centre view's frame.

    ``inverse`` maps the other way (a centre-frame map into the view's own frame, approximately:
    the smooth disparity is evaluated at the view's pixel).
    """
    h, w = disparity.shape
    if grid is None:
        grid = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    xx, yy = grid
    sign = np.float32(1.0 if inverse else -1.0)
    map_x = xx + sign * disparity * np.float32(dv)
    map_y = yy + sign * disparity * np.float32(du)
    return cv2.remap(np.asarray(image, np.float32), map_x, map_y, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REFLECT_101)


#: The ``"poly"`` fit samples every this many pixels of the small (area-downsampled) log-ratio
#: map in each axis: the map is low-passed at ``sigma_px`` (2 small px), so a quarter of its samples
#: carry its information for a polynomial of low degree; the fit's time falls by about 4.
FIT_STRIDE = 2


def _low_pass(image: np.ndarray, sigma_px: float) -> np.ndarray:
    return cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)


def _poly_basis(h: int, w: int, step: int, degree: int = 2) -> tuple[np.ndarray, np.ndarray, tuple[slice, slice]]:
    """Polynomial basis of total degree ``degree`` (terms x^i y^j, i + j <= degree; 6 terms for the
    quadratic) on a subsampled grid (N, T) and on the full grid (T, H, W)."""
    yy, xx = np.meshgrid(np.linspace(-1.0, 1.0, h, dtype=np.float32), np.linspace(-1.0, 1.0, w, dtype=np.float32),
                         indexing="ij")
    full = np.stack([xx ** (total - j) * yy ** j for total in range(degree + 1) for j in range(total + 1)])
    sub = (slice(step // 2, None, step), slice(step // 2, None, step))
    return full[:, sub[0], sub[1]].reshape(len(full), -1).T.astype(np.float64), full, sub


def _robust_fit(basis: np.ndarray, target: np.ndarray, weight: np.ndarray, iterations: int = 3
                ) -> tuple[np.ndarray, float]:
    """Weighted least squares (normal equations) with Tukey re-weighting; coefficients and the
    weighted residual RMS."""
    w = weight.astype(np.float64).copy()
    coef = np.zeros(basis.shape[1])
    ridge = 1e-9 * np.eye(basis.shape[1])
    for _ in range(iterations):
        xw = basis * w[:, None]
        coef = np.linalg.solve(xw.T @ basis + ridge, xw.T @ target)
        resid = target - basis @ coef
        scale = 1.4826 * float(np.median(np.abs(resid[weight > 0]))) + 1e-4 if np.any(weight > 0) else 1.0
        u = resid / (4.685 * scale)
        w = weight * np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)
    resid = target - basis @ coef
    rms = float(np.sqrt(np.sum(weight * resid**2) / max(float(weight.sum()), 1e-9)))
    return coef, rms


def flat_field(views: np.ndarray, coarse: np.ndarray | None, offsets: list[tuple[int, int]], mode: str = "poly",
               sigma_px: float = 8.0, weights: np.ndarray | None = None, threads: int | None = None,
               poly_degree: int = 2, passes: int = 1) -> FlatField:
    """Divide each view in ``offsets`` by its gain field relative to the centre (module docstring).

    ``views`` (U, V, H, W, 3) float32 (not modified); ``coarse`` the coarse sweep's smooth
    disparity (H, W) px (None: no alignment); ``weights`` (U, V, H, W) optional sample weights
    (saturated/black samples must not steer the fit).  The fields are smooth on the scale of
    ``sigma_px``, so they are estimated on views area-downsampled by ``sigma_px / 2`` and
    interpolated back (bilinear) before the division.  ``threads``: views corrected on that many
    threads (default all cores; each view on its own, so the result does not depend on it).
    ``poly_degree``: total degree of the ``"poly"`` mode's log-gain polynomial (2: quadratic).
    ``passes``: the field estimated again on the (small) view corrected by the fields so far, this
    many times in all, the fields multiplied; the full-size view is divided once.  The ratio of
    two low-passes is not the ratio of the gains where a gain curves within the low-pass (a bias
    of order ``sigma_px``² times the field's curvature: a moving falloff's residue); a second
    pass sees a nearly flat ratio, where the low-pass is unbiased.  The residual RMS and log-gain
    RMS reported are the first pass's (the fit of the whole field), the mean gain the product
    over passes.
    """
    if mode not in FLAT_FIELD_MODES:
        raise ValueError(f"flat-field mode must be one of {FLAT_FIELD_MODES}, got {mode!r}")
    if not 1 <= poly_degree <= 6:
        raise ValueError(f"flat-field poly_degree must lie in 1..6, got {poly_degree!r}")
    if passes < 1:
        raise ValueError(f"flat-field passes must be >= 1, got {passes!r}")
    out = FlatField(views=np.array(views, dtype=np.float32, copy=True))
    if mode == "none":
        return out
    u_n, v_n, h, w, _ = views.shape
    uc, vc = u_n // 2, v_n // 2
    factor = max(1, min(int(sigma_px // 2), min(h, w) // 16))
    hs, ws = max(h // factor, 4), max(w // factor, 4)
    sigma_s = sigma_px / factor

    def small(image: np.ndarray) -> np.ndarray:
        image = np.asarray(image, np.float32)
        return cv2.resize(image, (ws, hs), interpolation=cv2.INTER_AREA) if factor > 1 else image

    eps = np.float32(1e-3)
    ref = small(views[uc, vc])
    ref_w = small(weights[uc, vc]) if weights is not None else np.ones((hs, ws), np.float32)
    coarse_s = small(coarse) / np.float32(factor) if coarse is not None else None
    grid = np.meshgrid(np.arange(ws, dtype=np.float32), np.arange(hs, dtype=np.float32))
    basis, full_basis, sub = _poly_basis(hs, ws, FIT_STRIDE, poly_degree)
    border = max(1, int(min(hs, ws) * 0.05))
    inner = np.zeros((hs, ws), np.float32)
    inner[border:-border, border:-border] = 1.0
    fits: list = [None] * len(offsets)

    def centre_lows(wgt: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The weights' low-pass (+ eps) and the centre's weighted low-pass over it, for the
        low-pass modes: fixed per view, shared by its passes (None for ``"gain"``)."""
        if mode == "gain":
            return None
        w_low = _low_pass(wgt, sigma_s)[..., None] + eps
        return w_low, _low_pass(ref * wgt[..., None], sigma_s) / w_low

    def view_field(du: int, dv: int, view_s: np.ndarray, wgt: np.ndarray, use_align: bool,
                   lows: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, float, np.ndarray]:
        """One pass on a small view: its log-gain field in the view's own frame, the fit's residual
        RMS and the mean log ratio per channel (``lows`` from :func:`centre_lows`)."""
        aligned = align_to_centre(view_s, coarse_s, du, dv, grid) if use_align else view_s
        if mode == "gain":
            ratio = ((aligned * wgt[..., None]).sum(axis=(0, 1)) + eps) / ((ref * wgt[..., None]).sum(axis=(0, 1)) + eps)
            log_field = np.broadcast_to(np.log(ratio).astype(np.float32), view_s.shape)
            log_ratio = np.log(ratio)
            residual = 0.0
        else:
            # low-pass of the weighted image over the low-pass of the weights: masked samples do not leak in
            w_low, centre_low = lows
            view_low = _low_pass(aligned * wgt[..., None], sigma_s) / w_low
            log_map = np.log(np.maximum(view_low, eps)) - np.log(np.maximum(centre_low, eps))
            if mode in ("lowpass", "lowpass_naive"):
                log_field = log_map
                log_ratio = log_map[border:-border, border:-border].reshape(-1, 3).mean(axis=0)
                residual = 0.0
            else:
                fit_w = (wgt * np.minimum(w_low[..., 0] / (1 + eps), 1.0))[sub].ravel()
                log_field = np.empty_like(view_s)
                rms = []
                log_ratio = np.zeros(3)
                for ch in range(3):
                    coef, resid = _robust_fit(basis, log_map[..., ch][sub].ravel().astype(np.float64), fit_w)
                    log_field[..., ch] = np.tensordot(coef.astype(np.float32), full_basis, axes=1)
                    log_ratio[ch] = coef[0]
                    rms.append(resid)
                residual = float(np.max(rms))
        log_field = np.ascontiguousarray(log_field, dtype=np.float32)
        # the field lives in the centre's frame; the view's pixel q sees it at q + d (du, dv)
        if use_align:
            log_field = align_to_centre(log_field, coarse_s, du, dv, grid, inverse=True)
        return log_field, residual, log_ratio

    def one(i: int) -> None:  # one view (threads write disjoint views; the dicts are filled in order below)
        du, dv = offsets[i]
        view = out.views[uc + du, vc + dv]
        view_s = small(view)
        use_align = coarse_s is not None and mode != "lowpass_naive"
        view_w = small(weights[uc + du, vc + dv]) if weights is not None else np.ones((hs, ws), np.float32)
        wgt = (align_to_centre(view_w, coarse_s, du, dv, grid) if use_align else view_w) * ref_w * inner
        # the first pass's fit is the evidence; later passes correct the small view and add their fields
        lows = centre_lows(wgt)
        log_field, residual, log_ratio = view_field(du, dv, view_s, wgt, use_align, lows)
        first_rms = float(np.sqrt(np.mean(log_field.astype(np.float64) ** 2)))
        for _ in range(passes - 1):
            more, _, more_ratio = view_field(du, dv, view_s / np.exp(log_field), wgt, use_align, lows)
            log_field = log_field + more
            log_ratio = log_ratio + more_ratio
        gain_s = np.exp(log_field)
        gain = cv2.resize(gain_s, (w, h), interpolation=cv2.INTER_LINEAR) if factor > 1 else gain_s
        out.views[uc + du, vc + dv] = view / gain
        fits[i] = (residual, first_rms, float(np.exp(np.mean(log_ratio))))

    run_strips(one, range(len(offsets)), threads)
    for (du, dv), (residual, log_gain_rms, mean_gain) in zip(offsets, fits):
        out.residual_rms[(du, dv)] = residual
        out.log_gain_rms[(du, dv)] = log_gain_rms
        out.mean_gain[(du, dv)] = mean_gain
    return out


def saturation_weights(views: np.ndarray, peak: np.ndarray | None = None) -> np.ndarray | None:
    """(U, V, H, W) float32: 0 where a view is saturated (dilated by 1 px) or black, else 1; None if all 1.
    ``peak``: ``channel_max(views)`` when the caller has it (one pass over the light field fewer)."""
    if peak is None:
        peak = channel_max(np.asarray(views, np.float32))
    saturated = peak >= SATURATION_LEVEL
    weights = np.ones(peak.shape, np.float32)
    kernel = np.ones((3, 3), np.uint8)
    for a in range(peak.shape[0]):
        for b in range(peak.shape[1]):
            if saturated[a, b].any():
                weights[a, b][cv2.dilate(saturated[a, b].astype(np.uint8), kernel) > 0] = 0.0
    weights[peak <= BLACK_LEVEL] = 0.0
    return None if float(weights.min()) >= 1.0 else weights


def sample_weights(views: np.ndarray, sigma: float, coarse: np.ndarray, offsets: list[tuple[int, int]],
                   base: np.ndarray | None = None, specular: bool = True,
                   specular_margin: float = 0.06) -> np.ndarray | None:
    """Weights of each view's sample *in the centre view's frame* (U, V, H, W), or None if all 1.

    Entry ``[s][p]`` weighs the sample of view ``s`` that the coarse disparity brings onto the
    centre pixel ``p``; the weight does not depend on the disparity label, so the weighted
    mean over views is normalised alike at every label (per-label exclusion would favour the
    labels at which the bad samples fall out).  ``base`` (saturation/black, in each view's own
    frame, :func:`saturation_weights`) is carried into the centre's frame; with ``specular``,
    samples brighter than the cross-view median by more than ``4 σ`` plus ``specular_margin``
    of the median fall linearly to 0 at twice that excess.  The centre view's own weights
    stay 1: it is the reference, there is nothing to replace it with.
    """
    views = np.asarray(views, np.float32)
    u_n, v_n, h, w, _ = views.shape
    uc, vc = u_n // 2, v_n // 2
    grid = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    weights = np.ones((u_n, v_n, h, w), np.float32)
    greys = {}
    for du, dv in offsets:
        if base is not None:
            weights[uc + du, vc + dv] = align_to_centre(base[uc + du, vc + dv], coarse, du, dv, grid)
        if specular:
            greys[(du, dv)] = align_to_centre(channel_mean(views[uc + du, vc + dv]), coarse, du, dv, grid)
    if specular and greys:
        stack = np.stack([channel_mean(views[uc, vc])] + list(greys.values()))
        median = np.median(stack, axis=0)
        threshold = 4.0 * sigma + specular_margin * median
        for (du, dv), grey in greys.items():
            excess = grey - median - threshold
            weights[uc + du, vc + dv] *= np.clip(1.0 - excess / np.maximum(threshold, 1e-6), 0.0, 1.0)
    weights = np.clip(weights, 0.0, 1.0)
    return None if float(weights.min()) >= 0.999 else weights


def bad_views(views: np.ndarray, weights: np.ndarray | None, flat: FlatField | None,
              offsets: list[tuple[int, int]], max_bad_share: float = 0.5, max_residual: float = 0.2,
              gain_limits: tuple[float, float] = (1 / 16, 16.0)) -> dict[tuple[int, int], str]:
    """Views that cannot be matched, with the reason, as {(du, dv): reason} (module docstring)."""
    views = np.asarray(views)
    u_n, v_n = views.shape[:2]
    uc, vc = u_n // 2, v_n // 2
    bad: dict[tuple[int, int], str] = {}
    for du, dv in [(0, 0)] + list(offsets):
        view = views[uc + du, vc + dv]
        peak = channel_max(view)
        sat = float(np.mean(peak >= SATURATION_LEVEL))
        dark = float(np.mean(peak <= BLACK_LEVEL))
        if sat > max_bad_share:
            bad[(du, dv)] = f"saturated over {100 * sat:.0f} % of its area"
        elif dark > max_bad_share:
            bad[(du, dv)] = f"black over {100 * dark:.0f} % of its area"
        elif flat is not None and (du, dv) in flat.residual_rms:
            gain = flat.mean_gain.get((du, dv), 1.0)
            if not gain_limits[0] <= gain <= gain_limits[1]:
                bad[(du, dv)] = f"brightness {gain:.3g}x the centre view's"
            elif flat.residual_rms[(du, dv)] > max_residual:
                bad[(du, dv)] = (f"brightness cannot be matched to the centre view (smooth-gain fit leaves "
                                 f"{100 * flat.residual_rms[(du, dv)]:.0f} % RMS)")
    return bad
