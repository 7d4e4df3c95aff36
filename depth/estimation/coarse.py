"""A coarse disparity sweep: the disparity range of a light field and a smooth disparity map.

Used before the cost volumes (``depth.pipeline``, stage ``coarse``) for two things:

* **the label range** when neither the configuration nor the file's metadata gives one (a
  benchmark folder's ``parameters.cfg`` may; the project's generators never do): the 2nd-98th
  percentile of the confident coarse disparities, padded by a quarter of their span and at
  least ``min_pad_px``;
* **parallax-aware photometric correction** (:mod:`depth.estimation.photometric`): a smooth map
  that brings every view roughly into register with the centre view, so that comparing their
  low-passes compares the same skin.

The sweep must work before any brightness correction, so its cost is invariant to a view's
gain: the absolute difference of the *gradients of the log* grey images (a constant gain is an
offset of the log, gone in the gradient; a smooth vignetting leaves only its own small
gradient), aggregated over a box, on views downsampled by ``scale`` (area), using the ring of
views ``ring`` steps from the centre.  Winner-takes-all with a parabola, a peak-ratio
confidence, and a confidence-weighted smoothing give the map.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from depth.estimation.channels import channel_mean
from depth.lightfield.strips import run_strips

__all__ = ["CoarseSweep", "coarse_sweep", "log_grey"]

#: Labels per task of the sweep's threads (any size gives the same result).
_LABEL_BLOCK = 8


@dataclass(frozen=True)
class CoarseSweep:
    """Result of :func:`coarse_sweep` (disparities in px of the full-resolution views)."""

    disparity: np.ndarray  # (H, W) float32, smooth, full resolution
    range_px: tuple[float, float]  # padded label range
    spread_px: tuple[float, float]  # 1st and 99th percentiles of the confident disparities
    confident_share: float


def log_grey(view: np.ndarray, floor: float = 0.02) -> np.ndarray:
    """``log(grey + floor)`` of an (H, W[, 3]) view, float32 (grey = channel mean)."""
    view = np.asarray(view, np.float32)
    grey = channel_mean(view) if view.ndim == 3 else view
    return np.log(grey + np.float32(floor))


def _shift(image: np.ndarray, dy: float, dx: float) -> np.ndarray:
    """``I(y + dy, x + dx)`` by bilinear interpolation (reflected borders)."""
    matrix = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(image, matrix, (image.shape[1], image.shape[0]),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT_101)


def _grad(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=1, scale=0.5, borderType=cv2.BORDER_REFLECT)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=1, scale=0.5, borderType=cv2.BORDER_REFLECT)
    return gx, gy


def coarse_sweep(views: np.ndarray, offsets: list[tuple[int, int]], search_px: tuple[float, float] = (-3.0, 3.0),
                 scale: int = 2, ring: int = 2, step_px: float = 0.05, window: int = 7,
                 min_pad_px: float = 0.08, pad_share: float = 0.4, weights: np.ndarray | None = None) -> CoarseSweep:
    """Sweep ``search_px`` (full-resolution px) with a gain-invariant cost (module docstring).

    ``views`` (U, V, H, W, 3) float; ``offsets`` the usable (du, dv) views (the ring at
    ``min(ring, centre)`` steps is taken from them, else all of them); ``weights`` (U, V, H, W)
    optional per-pixel validity of the views (0 = do not use).
    """
    u_n, v_n, h, w = views.shape[:4]
    uc, vc = u_n // 2, v_n // 2
    r = min(ring, uc, vc)
    chosen = [o for o in offsets if max(abs(o[0]), abs(o[1])) == r] or list(offsets)
    if min(h, w) < 32 * scale:  # small views: no downsampling
        scale = 1
    size = (max(w // scale, 8), max(h // scale, 8))

    def small(image: np.ndarray) -> np.ndarray:
        return cv2.resize(image, size, interpolation=cv2.INTER_AREA) if scale > 1 else image

    ref_gx, ref_gy = _grad(small(log_grey(views[uc, vc])))
    ref_w = small(weights[uc, vc]) if weights is not None else None
    labels = np.arange(search_px[0], search_px[1] + 1e-9, step_px)
    cost = np.zeros((labels.size,) + ref_gx.shape, np.float32)
    total = np.zeros_like(cost) if weights is not None else None
    small_views = [(du, dv, small(log_grey(views[uc + du, vc + dv])),
                    small(weights[uc + du, vc + dv]) if weights is not None else None) for du, dv in chosen]

    def sweep(k0: int) -> None:
        # a block of labels, each summed over the views in the same order: the same bits on any
        # number of threads (OpenCV releases the GIL, so the blocks run on every core)
        for k in range(k0, min(k0 + _LABEL_BLOCK, labels.size)):
            ds = labels[k] / scale  # in coarse px
            for du, dv, lg, wv in small_views:
                gx, gy = _grad(_shift(lg, -ds * du, -ds * dv))
                term = cv2.add(cv2.absdiff(gx, ref_gx), cv2.absdiff(gy, ref_gy))
                if wv is not None:
                    wk = _shift(wv, -ds * du, -ds * dv) * ref_w
                    term *= wk
                    total[k] += wk
                cost[k] += term

    run_strips(sweep, range(0, labels.size, _LABEL_BLOCK))
    if total is not None:
        cost /= np.maximum(total, 1e-6)
    k = 2 * (window // 2) + 1
    for i in range(labels.size):
        cost[i] = cv2.boxFilter(cost[i], cv2.CV_32F, (k, k), borderType=cv2.BORDER_REFLECT)
    best = np.argmin(cost, axis=0)
    c0 = np.take_along_axis(cost, best[None], 0)[0]
    lo = np.take_along_axis(cost, np.clip(best - 1, 0, labels.size - 1)[None], 0)[0]
    hi = np.take_along_axis(cost, np.clip(best + 1, 0, labels.size - 1)[None], 0)[0]
    curv = lo - 2 * c0 + hi
    frac = np.where(curv > 1e-9, (lo - hi) / (2 * np.maximum(curv, 1e-9)), 0.0)
    interior = (best > 0) & (best < labels.size - 1)
    disp = labels[best] + np.where(interior, np.clip(frac, -0.5, 0.5), 0.0) * step_px
    # peak ratio against the best cost at least ~0.25 px away
    far = np.abs(np.arange(labels.size)[:, None, None] - best[None]) * step_px >= 0.25
    second = np.where(far, cost, np.inf).min(axis=0)
    confidence = 1.0 - c0 / np.maximum(second, 1e-9)
    confidence = np.where(interior, confidence, 0.0)
    margin = min(max(2, window // 2 + 1), (min(best.shape) - 1) // 4)
    inner = np.zeros_like(interior)
    inner[margin:best.shape[0] - margin, margin:best.shape[1] - margin] = True
    conf_inner = confidence[inner]
    threshold = float(np.quantile(conf_inner, 0.5)) if conf_inner.size else 0.0
    confident = inner & (confidence >= threshold) & (confidence > 0)
    values = disp[confident] if confident.any() else disp[inner].ravel()
    if values.size == 0:
        values = disp.ravel()
    p_lo, p_hi = (float(np.percentile(values, 1)), float(np.percentile(values, 99)))
    pad = max(min_pad_px, pad_share * (p_hi - p_lo))
    range_px = (max(search_px[0], p_lo - pad), min(search_px[1], p_hi + pad))
    # smooth map: confidence-weighted Gaussian of a median-filtered WTA map
    med = cv2.medianBlur(disp.astype(np.float32), 5)
    wgt = (confident.astype(np.float32) + 1e-3)
    sigma = 4.0
    num = cv2.GaussianBlur(med * wgt, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    den = cv2.GaussianBlur(wgt, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    smooth = np.clip(num / den, p_lo, p_hi)
    full = cv2.resize(smooth.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    return CoarseSweep(disparity=full, range_px=(float(range_px[0]), float(range_px[1])),
                       spread_px=(p_lo, p_hi), confident_share=float(confident.mean()))
