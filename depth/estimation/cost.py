"""Matching costs and cost volumes, Eq. 6-11 of Ko et al. 2018 (after Jeon et al. 2015).

For every disparity label ``d`` (``κ`` pixels per label, offset ``disp_min``) and every
sub-aperture view ``s`` other than the centre ``s_c``, the view is sampled at ``l + Δl`` with
``Δl = (disp_min + d κ)(s_c - s)`` (Eq. 5 / :mod:`depth.estimation.shift`) and compared with the centre
view:

* ``C_SAD`` (Eq. 7): ``min(|I(s_c, l) - I(s, l + Δl)|, τ1)``, the absolute difference averaged
  over the RGB channels before truncation;
* ``C_SSD`` (Eq. 10): ``min((I(s_c, l) - I(s, l + Δl))², τ1)`` on one channel;
* ``C_SGSD`` (Eq. 8): ``λ_s min(SDiff_x, τ2) + (1 - λ_s) min(SDiff_y, τ2)``, squared differences
  of the x / y gradients (central differences of the grey image), with the per-view direction
  weight ``λ_s = |Δv| / (|Δu| + |Δv|)`` (Jeon et al.'s β: a view displaced horizontally weighs
  the x gradient);
* the sum over ``W_l`` (a (2w+1)² box around ``l``) and over the views ``S``.  Sums are taken as
  means (divided by the window area and by ``|S|``), which changes no minimiser and keeps the
  costs in the units of the truncation values whatever the view count.

``C_μ1`` (Eq. 6) = ``(1 - α_μ1) C_SAD + α_μ1 C_SGSD`` on the RGB views (after the illumination
stage); ``C_μ2`` (Eq. 9) = ``(1 - α_μ2) C_SSD + α_μ2 C_SGSD`` on the HSV value channel after a
bilateral filter; ``C_μ`` (Eq. 11) = ``(1 - α_μ) C_μ1 + α_μ C_μ2``.

:func:`build_cost_volumes` accumulates the terms label slice by label slice while it walks the
views, so it holds four (L, H, W) float32 accumulators per thread and one view's spectra - never
a (views × labels × H × W) array.  Its inner loop is the per-pixel functions below
(:func:`sad_term`, :func:`ssd_term`, :func:`sgsd_term`) written with OpenCV kernels on reused
buffers; a test checks that the two agree.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterable

import cv2
import numpy as np

from depth.estimation.channels import channel_max
from depth.estimation.shift import make_shifter

__all__ = [
    "sad_term", "ssd_term", "sgsd_term", "window_mean", "direction_weight", "gradients",
    "value_channel", "label_disparities", "build_cost_volumes", "combine_costs",
    "cost_volume_bytes", "fill_blind_pixels", "half_labels", "check_cost_inputs",
]


def sad_term(ref: np.ndarray, target: np.ndarray, tau1: float) -> np.ndarray:
    """Truncated absolute difference of Eq. 7 for one view and label (before the window sum).

    ``ref``, ``target``: (H, W) or (H, W, C) intensities; channels are averaged.  Returns (H, W).
    """
    diff = np.abs(np.asarray(ref, np.float32) - np.asarray(target, np.float32))
    if diff.ndim == 3:
        diff = diff.mean(axis=2)
    return np.minimum(diff, np.float32(tau1))


def ssd_term(ref: np.ndarray, target: np.ndarray, tau1: float) -> np.ndarray:
    """Truncated squared difference of Eq. 10 (channels averaged).  Returns (H, W)."""
    diff = np.asarray(ref, np.float32) - np.asarray(target, np.float32)
    sq = diff * diff
    if sq.ndim == 3:
        sq = sq.mean(axis=2)
    return np.minimum(sq, np.float32(tau1))


def sgsd_term(ref_gx: np.ndarray, ref_gy: np.ndarray, tgt_gx: np.ndarray, tgt_gy: np.ndarray,
              lam: float, tau2: float) -> np.ndarray:
    """Eq. 8 summand: ``λ min((∇x I_c - ∇x I_s)², τ2) + (1 - λ) min((∇y I_c - ∇y I_s)², τ2)``."""
    tau = np.float32(tau2)
    dx = ref_gx - tgt_gx
    dy = ref_gy - tgt_gy
    return np.float32(lam) * np.minimum(dx * dx, tau) + np.float32(1.0 - lam) * np.minimum(dy * dy, tau)


def window_mean(cost: np.ndarray, radius: int) -> np.ndarray:
    """The ``Σ_{l ∈ W_l}`` of Eq. 7/8/10 as a mean over a (2r+1)² box; ``radius`` 0 = one pixel."""
    if radius <= 0:
        return cost
    k = 2 * int(radius) + 1
    return cv2.boxFilter(cost, cv2.CV_32F, (k, k), normalize=True, borderType=cv2.BORDER_REFLECT)


def direction_weight(du: float, dv: float) -> float:
    """λ of Eq. 8 for a view offset (du rows, dv columns) from the centre: ``|dv|/(|du|+|dv|)``."""
    total = abs(du) + abs(dv)
    if total == 0:
        raise ValueError("the centre view has no direction weight")
    return abs(dv) / total


def gradients(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference gradients (∂/∂x, ∂/∂y) of an (H, W) image, float32, per pixel."""
    image = np.asarray(image, np.float32)
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=1, scale=0.5, borderType=cv2.BORDER_REFLECT)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=1, scale=0.5, borderType=cv2.BORDER_REFLECT)
    return gx, gy


def value_channel(rgb: np.ndarray, diameter: int = 5, sigma_colour: float = 0.1,
                  sigma_space: float = 2.0) -> np.ndarray:
    """HSV value ``V = max(R, G, B)`` of an (H, W, 3) image, bilateral-filtered (Eq. 9's input).

    ``diameter`` (px), ``sigma_colour`` (intensity units, [0, 1] scale), ``sigma_space`` (px) are
    OpenCV ``bilateralFilter``'s; ``diameter`` 0 disables the filter.
    """
    value = channel_max(np.asarray(rgb, np.float32))
    if diameter <= 0:
        return value
    return cv2.bilateralFilter(value, int(diameter), float(sigma_colour), float(sigma_space),
                               borderType=cv2.BORDER_REFLECT)


def label_disparities(disp_min: float, disp_max: float, n_labels: int) -> tuple[np.ndarray, float]:
    """Disparity (px) of each label, evenly from ``disp_min`` to ``disp_max``, and the step κ."""
    if n_labels < 2:
        raise ValueError(f"n_labels must be at least 2, got {n_labels}")
    if not disp_max > disp_min:
        raise ValueError(f"disparity range must have disp_max > disp_min, got [{disp_min}, {disp_max}]")
    labels = np.linspace(disp_min, disp_max, n_labels)
    return labels, float(labels[1] - labels[0])


def cost_volume_bytes(n_labels: int, height: int, width: int, workers: int = 1) -> int:
    """Bytes :func:`build_cost_volumes` and the optimiser hold at their peak (estimate).

    Four float32 accumulators per worker thread while building; later the float64 unary term
    PyMaxflow needs beside the float32 volume (3 volumes) - whichever is larger, plus one.
    """
    return (max(4 * max(workers, 1), 3) + 1) * 4 * n_labels * height * width


def check_cost_inputs(views: np.ndarray, view_offsets: Iterable[tuple[int, int]] | None, gradient_norm: str,
                      alphas: Iterable[float]) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The checks both cost stages make: ``views`` as float32 and the list of view offsets
    (default: every view but the centre); ``ValueError`` for a bad norm, weight or empty list."""
    if gradient_norm not in ("squared", "absolute"):
        raise ValueError(f"gradient_norm must be 'squared' or 'absolute', got {gradient_norm!r}")
    for a in alphas:
        if not 0.0 <= a <= 1.0:
            raise ValueError(f"cost weights alpha must lie in [0, 1], got {a}")
    views = np.asarray(views, np.float32)
    u_n, v_n = views.shape[:2]
    uc, vc = u_n // 2, v_n // 2
    if view_offsets is None:
        view_offsets = [(u - uc, v - vc) for u in range(u_n) for v in range(v_n) if (u, v) != (uc, vc)]
    offsets = list(view_offsets)
    if not offsets:
        raise ValueError("no views other than the centre to match against")
    return views, offsets


def build_cost_volumes(
    views: np.ndarray,
    values: np.ndarray,
    disparities: np.ndarray,
    *,
    tau1: float = 0.5,
    tau2: float = 0.5,
    window_radius: int = 0,
    alpha_mu1: float = 0.5,
    alpha_mu2: float = 0.8,
    shift_method: str = "phase",
    view_offsets: Iterable[tuple[int, int]] | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    with_mu2: bool = True,
    gradient_norm: str = "squared",
    validity: np.ndarray | None = None,
    tau_ssd: float | None = None,
    sample_weights: np.ndarray | None = None,
    view_weights: dict[tuple[int, int], float] | None = None,
    split_labels: dict | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Cost volumes ``C_μ1`` (Eq. 6) and ``C_μ2`` (Eq. 9), each (L, H, W) float32.

    Parameters
    ----------
    views : ndarray (U, V, H, W, 3) float32
        RGB sub-aperture views (after the illumination stage); U, V odd.
    values : ndarray (U, V, H, W) float32
        The bilateral-filtered HSV value channel of each view (:func:`value_channel`).
    disparities : ndarray (L,)
        Disparity of each label in pixels (``disp_min + d κ``).
    tau1, tau2 : float
        Truncations of the intensity (Eq. 7/10) and gradient (Eq. 8) terms.
    window_radius : int
        ``W_l`` = (2w+1)² box; 0 = per pixel (the guided cost-slice filter aggregates later).
    alpha_mu1, alpha_mu2 : float in [0, 1]
        Weights of the gradient term in Eq. 6 and Eq. 9.
    shift_method : {"phase", "sinc", "cubic", "linear"}
        Eq. 5's phase shift, or interpolation (faster; ``"sinc"``: the 8-tap Lanczos kernel of
        :class:`depth.estimation.shift.SeparableShifter`).
    view_offsets : iterable of (du, dv), optional
        Offsets from the centre of the views to use (default: all but the centre).
    workers : int
        Threads over the views (each with its own accumulators, summed at the end; NumPy,
        OpenCV and scipy.fft release the GIL).
    progress : callable(done, total), optional
        Called after each view.
    with_mu2 : bool
        Build ``C_μ2`` too (else it is returned as None and ``values`` may be None).
    gradient_norm : {"squared", "absolute"}
        ``"squared"`` is Eq. 8's SGSD; ``"absolute"`` the truncated absolute gradient difference
        of Jeon et al. (their GRAD term), for the baseline.
    validity : ndarray (U, V, H, W) in [0, 1], optional
        Per-view weight maps (e.g. the decoder's lenslet-edge and vignetting weights).  Each
        view's terms are weighted by its validity at ``l + Δl`` times the centre's at ``l``,
        and the sum over views becomes a weighted mean (a pixel no view sees gets cost 0).
    sample_weights : ndarray (U, V, H, W) in [0, 1], optional
        Weight of each view's sample in the *centre* view's frame, the same at every label
        (``depth.estimation.photometric.sample_weights``); multiplies the validity weight.
    view_weights : dict {(du, dv): weight}, optional
        One weight per view (e.g. inverse noise variance, ``depth.pipeline``); the sum over
        views becomes the weighted mean.  Costs nothing extra per label.
    tau_ssd : float, optional
        Truncation of the squared value difference of Eq. 10 (default ``tau1``, as in the
        paper, which uses one τ1 for Eq. 7 and Eq. 10).
    split_labels : dict, optional
        When given, the views are accumulated in two interleaved halves (at least two chunks,
        whatever ``workers``) and ``split_labels["a"]``, ``["b"]`` receive each half's
        fractional winner-takes-all label of C_μ1 (box-aggregated 5x5, parabola): the
        agreement between views that ``depth.estimation.uncertainty`` uses.
    """
    tau_ssd = float(tau1 if tau_ssd is None else tau_ssd)
    views, view_offsets = check_cost_inputs(views, view_offsets, gradient_norm, (alpha_mu1, alpha_mu2))
    squared = gradient_norm == "squared"
    u_n, v_n, h, w, _ = views.shape
    uc, vc = u_n // 2, v_n // 2
    disparities = np.asarray(disparities, np.float64)
    n_labels = disparities.size
    ref = np.ascontiguousarray(np.moveaxis(views[uc, vc], -1, 0))  # (3, H, W)
    ref_grey3 = ref[0] + ref[1] + ref[2]  # 3 x grey: the grey difference is taken x3, scaled below
    ref_v = np.ascontiguousarray(values[uc, vc], dtype=np.float32) if with_mu2 else None
    max_shift = float(np.abs(disparities).max()) * max(uc, vc, 1)
    lock = threading.Lock()
    done = [0]
    has_validity = validity is not None
    weighted = has_validity or sample_weights is not None
    if has_validity:
        validity = np.clip(np.asarray(validity, np.float32), 0.0, 1.0)
        if validity.shape != views.shape[:4]:
            raise ValueError(f"validity must have shape {views.shape[:4]}, got {validity.shape}")
    if sample_weights is not None:
        sample_weights = np.clip(np.asarray(sample_weights, np.float32), 0.0, 1.0)
        if sample_weights.shape != views.shape[:4]:
            raise ValueError(f"sample_weights must have shape {views.shape[:4]}, got {sample_weights.shape}")
    if weighted:
        ref_w = np.ascontiguousarray(validity[uc, vc]) if has_validity else np.ones((h, w), np.float32)

    def accumulate(offsets: list[tuple[int, int]]) -> list[np.ndarray | None]:
        c_sad = np.zeros((n_labels, h, w), np.float32)
        g_mu1 = np.zeros_like(c_sad)
        c_ssd = np.zeros_like(c_sad) if with_mu2 else None
        g_mu2 = np.zeros_like(c_sad) if with_mu2 else None
        w_sum = np.zeros_like(c_sad) if weighted else None
        scratch = _Scratch(h, w)
        wgt = None
        for du, dv in offsets:
            lam = direction_weight(du, dv)
            extra = []
            if with_mu2:
                extra.append(values[uc + du, vc + dv][..., None])
            if has_validity:
                extra.append(validity[uc + du, vc + dv][..., None])
            fixed_w = None
            vw = 1.0 if view_weights is None else float(view_weights.get((du, dv), 1.0))
            if weighted:
                fixed_w = ref_w if sample_weights is None else np.ascontiguousarray(
                    ref_w * sample_weights[uc + du, vc + dv])
                if vw != 1.0:
                    fixed_w = np.ascontiguousarray(fixed_w * np.float32(vw))
                vw = 1.0  # carried by the weight maps
            stack = views[uc + du, vc + dv]
            if extra:
                stack = np.concatenate([stack] + extra, axis=2)
            shifter = make_shifter(stack, shift_method, max_shift, 1)
            for k, disp in enumerate(disparities):
                # Δl = d κ (s_c - s): sample view s at l - disp * (du, dv).
                planes = shifter.shift_planes(-disp * du, -disp * dv)  # row-strided views are fine for OpenCV
                r, g, b = planes[:3]
                if weighted:
                    if has_validity:
                        wgt = cv2.multiply(np.clip(planes[-1], 0.0, 1.0), fixed_w, dst=scratch.w)
                    else:
                        wgt = fixed_w
                    cv2.add(w_sum[k], wgt, dst=w_sum[k])
                # Eq. 7: mean over RGB of |I_c - I_s|, truncated at τ1 (kept x3 until the end).
                sad = cv2.absdiff(ref[0], r, dst=scratch.a)
                cv2.add(sad, cv2.absdiff(ref[1], g, dst=scratch.b), dst=sad)
                cv2.add(sad, cv2.absdiff(ref[2], b, dst=scratch.b), dst=sad)
                cv2.min(sad, 3.0 * tau1, dst=sad)
                if weighted:
                    cv2.multiply(sad, wgt, dst=sad)
                cv2.scaleAdd(sad, vw, c_sad[k], dst=c_sad[k])
                # Eq. 8 on the grey image: ∇ is linear, so ∇I_c - ∇I_s = ∇(I_c - I_s).
                grey_diff = cv2.subtract(ref_grey3, cv2.add(cv2.add(r, g, dst=scratch.a), b, dst=scratch.a),
                                         dst=scratch.a)
                _accumulate_sgsd(g_mu1[k], grey_diff, lam, tau2, 0.5 / 3.0, scratch, squared, wgt, vw)
                if not with_mu2:
                    continue
                # Eq. 10 and Eq. 8 on the value channel.
                v_diff = cv2.subtract(ref_v, planes[3], dst=scratch.a)
                sq = cv2.multiply(v_diff, v_diff, dst=scratch.b)
                cv2.min(sq, tau_ssd, dst=sq)
                if weighted:
                    cv2.multiply(sq, wgt, dst=sq)
                cv2.scaleAdd(sq, vw, c_ssd[k], dst=c_ssd[k])
                _accumulate_sgsd(g_mu2[k], v_diff, lam, tau2, 0.5, scratch, squared, wgt, vw)
            if progress is not None:
                with lock:
                    done[0] += 1
                    progress(done[0], len(view_offsets))
        return [c_sad, g_mu1, c_ssd, g_mu2, w_sum]

    n_threads = max(1, min(int(workers), len(view_offsets)))
    n_chunks = max(n_threads, 2) if split_labels is not None and len(view_offsets) >= 2 else n_threads
    chunks = [view_offsets[i::n_chunks] for i in range(n_chunks)]
    if n_threads == 1:
        parts = [accumulate(chunk) for chunk in chunks]
    else:
        with ThreadPoolExecutor(n_threads) as pool:
            parts = list(pool.map(accumulate, chunks))
    if split_labels is not None and len(parts) >= 2:
        for key, part in zip(("a", "b"), parts[:2]):
            split_labels[key] = _half_labels(part, alpha_mu1)
    c_sad, g_mu1, c_ssd, g_mu2, w_sum = parts[0]
    for extra in parts[1:]:
        for acc, more in zip((c_sad, g_mu1, c_ssd, g_mu2, w_sum), extra):
            if acc is not None:
                acc += more
    del parts
    total_weight = len(view_offsets) if view_weights is None or weighted else \
        sum(float(view_weights.get(o, 1.0)) for o in view_offsets)
    scale = 1.0 / max(total_weight, 1e-12)
    c_mu1, c_mu2 = c_sad, c_ssd  # reuse the buffers
    for k in range(n_labels):
        c_mu1[k] = cv2.addWeighted(c_sad[k], (1 - alpha_mu1) * scale / 3.0, g_mu1[k], alpha_mu1 * scale, 0.0)
        if with_mu2:
            c_mu2[k] = cv2.addWeighted(c_ssd[k], (1 - alpha_mu2) * scale, g_mu2[k], alpha_mu2 * scale, 0.0)
        if weighted:  # weighted mean over the views instead of the plain mean
            inv = np.float32(len(view_offsets)) / np.maximum(w_sum[k], np.float32(1e-6))
            inv[w_sum[k] < 1e-6] = 0.0
            c_mu1[k] *= inv
            if with_mu2:
                c_mu2[k] *= inv
    if weighted:
        fill_blind_pixels([c_mu1, c_mu2] if with_mu2 else [c_mu1], (w_sum < 1e-6).all(axis=0), tau1)
    for k in range(n_labels):
        c_mu1[k] = window_mean(c_mu1[k], window_radius)
        if with_mu2:
            c_mu2[k] = window_mean(c_mu2[k], window_radius)
    return c_mu1, c_mu2


def _half_labels(part: list, alpha_mu1: float) -> np.ndarray:
    """Fractional WTA label (H, W) of one half's C_μ1 (:func:`half_labels` of its sums)."""
    c_sad, g_mu1, w_sum = part[0], part[1], part[4]
    cost1 = np.empty_like(c_sad)
    for k in range(c_sad.shape[0]):
        cost1[k] = cv2.addWeighted(c_sad[k], (1 - alpha_mu1) / 3.0, g_mu1[k], alpha_mu1, 0.0)
    return half_labels(cost1, w_sum)


class _Scratch:
    """Reused (H, W) float32 buffers of the inner loop (no allocation per label)."""

    def __init__(self, h: int, w: int) -> None:
        self.a, self.b, self.c, self.d, self.w = (np.empty((h, w), np.float32) for _ in range(5))


def _accumulate_sgsd(acc: np.ndarray, diff: np.ndarray, lam: float, tau2: float, grad_scale: float,
                     scratch: _Scratch, squared: bool = True, weight: np.ndarray | None = None,
                     view_weight: float = 1.0) -> None:
    """``acc += λ min((∂x diff)², τ2) + (1-λ) min((∂y diff)², τ2)`` (Eq. 8), with OpenCV kernels."""
    gx = cv2.Sobel(diff, cv2.CV_32F, 1, 0, dst=scratch.c, ksize=1, scale=grad_scale,
                   borderType=cv2.BORDER_REFLECT)
    gy = cv2.Sobel(diff, cv2.CV_32F, 0, 1, dst=scratch.d, ksize=1, scale=grad_scale,
                   borderType=cv2.BORDER_REFLECT)
    if squared:
        cv2.multiply(gx, gx, dst=gx)
        cv2.multiply(gy, gy, dst=gy)
    else:
        np.abs(gx, out=gx)
        np.abs(gy, out=gy)
    cv2.min(gx, float(tau2), dst=gx)
    cv2.min(gy, float(tau2), dst=gy)
    if weight is not None:
        cv2.multiply(gx, weight, dst=gx)
        cv2.multiply(gy, weight, dst=gy)
    cv2.scaleAdd(gx, float(lam) * view_weight, acc, dst=acc)
    cv2.scaleAdd(gy, float(1.0 - lam) * view_weight, acc, dst=acc)


def combine_costs(c_mu1: np.ndarray, c_mu2: np.ndarray, alpha_mu: float) -> np.ndarray:
    """``C_μ = (1 - α_μ) C_μ1 + α_μ C_μ2`` (Eq. 11), float32."""
    if not 0.0 <= alpha_mu <= 1.0:
        raise ValueError(f"alpha_mu must lie in [0, 1], got {alpha_mu}")
    return (np.float32(1.0 - alpha_mu) * c_mu1 + np.float32(alpha_mu) * c_mu2).astype(np.float32)


def fill_blind_pixels(volumes: list[np.ndarray], blind: np.ndarray, tau1: float) -> None:
    """Give the pixels that no view sees at any label (``blind``, (H, W) bool) a flat cost curve
    at each volume's median level, in place (a zero curve would look like a perfect match at
    every label)."""
    if not blind.any():
        return
    for vol in volumes:
        level = np.float32(np.median(vol[:, ~blind])) if (~blind).any() else np.float32(tau1)
        vol[:, blind] = level


def half_labels(cost1: np.ndarray, w_sum: np.ndarray | None) -> np.ndarray:
    """Fractional WTA label (H, W) of one half of the views' C_μ1 (sums over the half's views,
    normalised by ``w_sum`` when weighted), box-aggregated 5x5, parabola (agreement evidence)."""
    n = cost1.shape[0]
    cost = np.empty_like(cost1)
    for k in range(n):
        slice_k = cost1[k] if w_sum is None else cost1[k] / np.maximum(w_sum[k], np.float32(1e-6))
        cost[k] = cv2.boxFilter(slice_k, cv2.CV_32F, (5, 5), borderType=cv2.BORDER_REFLECT)
    best = np.argmin(cost, axis=0)
    c0 = np.take_along_axis(cost, best[None], 0)[0]
    cm = np.take_along_axis(cost, np.clip(best - 1, 0, n - 1)[None], 0)[0]
    cp = np.take_along_axis(cost, np.clip(best + 1, 0, n - 1)[None], 0)[0]
    curvature = cm - 2 * c0 + cp
    offset = np.where(curvature > 1e-12, (cm - cp) / (2 * np.maximum(curvature, 1e-12)), 0.0)
    interior = (best > 0) & (best < n - 1)
    return (best + np.where(interior, np.clip(offset, -0.5, 0.5), 0.0)).astype(np.float32)
