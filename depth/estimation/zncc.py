"""A zero-mean normalised cross-correlation (ZNCC) cost volume, a term that can join C_μ (Eq. 11).

Issue 10 names "a census- or ZNCC-like term inside C_μ" as one way to make the matching costs
invariant to a view's brightness.  ZNCC compares the centre view's grey patch with the shifted
view's patch after removing each patch's mean and dividing by its contrast, so a local gain
*and* offset of the view (vignetting, exposure, white balance that vary slowly across it)
leave it unchanged.  Per label ``d`` and view ``s``::

    a = grey of the centre view,  b = grey of view s sampled at p + d (s_c - s)   (Eq. 5's Δl)
    ZNCC = cov_W(a, b) / sqrt((var_W(a) + σ²) (var_W(b) + σ²))
    C_ZNCC(p, d) = mean over views of (1 - ZNCC) / 2                               in [0, 1]

with ``W`` a (2r+1)² box and ``σ`` the light field's noise (so that flat, noisy patches do not
count as confident matches).  :func:`blend_zncc` mixes it into C_μ:
``(1 - β) C_μ + β (median C_μ / median C_ZNCC) C_ZNCC``, the ratio of medians putting the two in
the same units.  ``depth.bench.zncc`` measures it (``DepthConfig.zncc_weight``).
"""

from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

from depth.estimation.channels import channel_mean
from depth.estimation.shift import PhaseShifter
from depth.lightfield.strips import run_strips

__all__ = ["zncc_cost_volume", "blend_zncc", "local_zncc", "CubicShifter", "keys_taps"]

#: Keys' cubic convolution parameter, as OpenCV's INTER_CUBIC.
KEYS_A = -0.75


def keys_taps(shift_px: float) -> tuple[int, np.ndarray]:
    """Integer part ``i`` and the 4 taps (float32) sampling ``x + shift_px`` from ``x + i - 1 ... x + i + 2``."""
    i = math.floor(shift_px)
    t = shift_px - i
    a = KEYS_A
    dist = np.array([1.0 + t, t, 1.0 - t, 2.0 - t])
    near = (a + 2) * dist**3 - (a + 3) * dist**2 + 1
    far = a * dist**3 - 5 * a * dist**2 + 8 * a * dist - 4 * a
    return i, np.where(dist <= 1.0, near, far).astype(np.float32)


class CubicShifter:
    """``shift(dy, dx)`` of one grey image by Keys' cubic convolution as two 4-tap passes.

    A translation is separable: the image is padded once (reflected) and each shift is an
    integer offset into the padding plus ``cv2.sepFilter2D`` with the taps of the fraction -
    several times faster than a general warp, the same interpolation as OpenCV's bicubic one
    away from the borders.
    """

    def __init__(self, image: np.ndarray, max_shift_px: float) -> None:
        self.h, self.w = image.shape
        self.margin = int(math.ceil(max_shift_px)) + 3
        self.padded = cv2.copyMakeBorder(np.ascontiguousarray(image, dtype=np.float32), *(self.margin,) * 4,
                                         cv2.BORDER_REFLECT_101)

    def shift(self, dy: float, dx: float) -> np.ndarray:
        """``I'(y, x) = I(y + dy, x + dx)`` (H, W) float32, as :func:`depth.estimation.shift.interp_shift`."""
        iy, ky = keys_taps(dy)
        ix, kx = keys_taps(dx)
        y0, x0 = self.margin + iy - 1, self.margin + ix - 1
        if min(y0, x0) < 0 or y0 + self.h + 3 > self.padded.shape[0] or x0 + self.w + 3 > self.padded.shape[1]:
            raise ValueError(f"shift ({dy}, {dx}) px exceeds the padding of {self.margin - 3} px")
        window = self.padded[y0:y0 + self.h + 3, x0:x0 + self.w + 3]
        out = cv2.sepFilter2D(window, cv2.CV_32F, kx, ky, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        return out[:self.h, :self.w]


def _box(image: np.ndarray, radius: int) -> np.ndarray:
    size = 2 * radius + 1
    return cv2.boxFilter(image, cv2.CV_32F, (size, size), borderType=cv2.BORDER_REFLECT)


def _grey(view: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(channel_mean(np.asarray(view, np.float32)))


#: Floor of a window's variance (grey levels², float32 rounding of a box filter on [0, 1] images
#: is ~1e-8), so that a flat window without noise (σ = 0) gives a ZNCC near 0, not 0/0 or a
#: rounding artefact; below the σ² of any real light field (the pipeline's σ >= 1/(255 sqrt 12),
#: σ² = 1.3e-6), so it changes nothing there.
_MIN_VARIANCE = np.float32(1e-7)


def _reference_stats(a: np.ndarray, radius: int, s2: np.float32) -> tuple[np.ndarray, np.ndarray]:
    """Window mean of ``a`` and the inverse of its window standard deviation (noise ``s2`` added)."""
    mu_a = _box(a, radius)
    var_a = np.maximum(_box(a * a, radius) - mu_a * mu_a, 0.0) + s2
    return mu_a, (1.0 / np.sqrt(np.maximum(var_a, _MIN_VARIANCE))).astype(np.float32)


def _zncc_against(ref: np.ndarray, mu_a: np.ndarray, inv_sd_a: np.ndarray, b: np.ndarray, radius: int,
                  s2: np.float32, tmp: np.ndarray) -> np.ndarray:
    """ZNCC (H, W) float32 of ``b`` against the reference (its :func:`_reference_stats`), unclipped;
    ``tmp`` (H, W) float32 scratch.  The inner loop of :func:`zncc_cost_volume`."""
    mu_b = _box(b, radius)
    np.multiply(b, b, out=tmp)
    var_b = _box(tmp, radius)
    var_b -= mu_b * mu_b
    np.maximum(var_b, 0.0, out=var_b)
    var_b += s2
    if s2 < _MIN_VARIANCE:  # var_b >= s2 already: the floor is needed (and costs a pass) only without noise
        np.maximum(var_b, _MIN_VARIANCE, out=var_b)
    np.multiply(ref, b, out=tmp)
    cov = _box(tmp, radius)
    cov -= mu_a * mu_b
    cov *= inv_sd_a
    np.sqrt(var_b, out=var_b)
    cov /= var_b
    return cov


def local_zncc(a: np.ndarray, b: np.ndarray, radius: int = 2, noise_sigma: float = 0.0) -> np.ndarray:
    """ZNCC (H, W) in [-1, 1] of two grey images over (2 ``radius`` + 1)² windows (module docstring)."""
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"local_zncc needs two grey images of one shape, got {a.shape} and {b.shape}")
    if radius < 1:
        raise ValueError(f"ZNCC window radius must be >= 1, got {radius}")
    s2 = np.float32(noise_sigma) ** 2
    mu_a, inv_sd_a = _reference_stats(a, radius, s2)
    return np.clip(_zncc_against(a, mu_a, inv_sd_a, b, radius, s2, np.empty_like(a)), -1.0, 1.0)


def zncc_cost_volume(views: np.ndarray, disparities: np.ndarray, offsets: Sequence[tuple[int, int]],
                     radius: int = 2, noise_sigma: float = 0.0, shift_method: str = "cubic",
                     view_weights: dict[tuple[int, int], float] | None = None, threads: int = 1,
                     sample_weights: np.ndarray | None = None) -> np.ndarray:
    """C_ZNCC (L, H, W) float32 in [0, 1]: the mean over ``offsets`` of (1 - ZNCC) / 2 per label.

    ``views`` (U, V, H, W, 3) float32 in [0, 1]; ``disparities`` (L,) px.  ``shift_method``:
    ``"phase"`` (Eq. 5, :class:`depth.estimation.shift.PhaseShifter`) or ``"cubic"`` (cubic
    convolution, :class:`CubicShifter`, several times faster); the pipeline passes the one its
    other costs use (measured: cubic's fraction-dependent blur biases the ZNCC as much as it
    biases C_μ on clean views).  ``view_weights``
    ``{(du, dv): w}`` makes the mean over views a weighted one (the pipeline passes each view's
    mean validity, so a lenslet camera's nearly blind corner views hardly count).  ``threads``:
    labels are computed on that many threads (OpenCV and NumPy release the GIL; each label's
    slice is summed over the views in the same order, so the result does not depend on it).
    ``sample_weights`` (U, V, H, W) in the centre view's frame (``depth.estimation.photometric.
    sample_weights``, the same at every label) weigh each view's ZNCC per pixel as well.
    """
    if shift_method not in ("phase", "cubic"):
        raise ValueError(f"ZNCC shift must be 'phase' or 'cubic', got {shift_method!r}")
    views = np.asarray(views, np.float32)
    u_n, v_n, h, w = views.shape[:4]
    uc, vc = u_n // 2, v_n // 2
    if not offsets:
        raise ValueError("zncc_cost_volume needs at least one view besides the centre")
    disparities = np.asarray(disparities, np.float64)
    ref = _grey(views[uc, vc])
    s2 = np.float32(noise_sigma) ** 2
    mu_a, inv_sd_a = _reference_stats(ref, radius, s2)
    out = np.zeros((disparities.size, h, w), np.float32)
    max_shift = float(np.abs(disparities).max()) * max(uc, vc, 1) + 2.0
    weights = {o: float((view_weights or {}).get(o, 1.0)) for o in offsets}
    total = sum(weights.values())
    if not total > 0:
        raise ValueError("zncc_cost_volume: the view weights sum to zero")
    if sample_weights is not None and np.shape(sample_weights) != views.shape[:4]:
        raise ValueError(f"zncc_cost_volume: sample_weights must have shape {views.shape[:4]}, "
                         f"got {np.shape(sample_weights)}")
    shifters = []
    for du, dv in offsets:
        if weights[(du, dv)] > 0:
            image = _grey(views[uc + du, vc + dv])
            wv = np.float32(weights[(du, dv)])
            if sample_weights is not None:
                wv = (wv * sample_weights[uc + du, vc + dv]).astype(np.float32)
            shifters.append((du, dv, wv,
                             PhaseShifter(image, max_shift) if shift_method == "phase" else CubicShifter(image, max_shift)))
    if sample_weights is not None:
        total = np.maximum(sum(wv for _, _, wv, _ in shifters), np.float32(1e-6))

    def label(k: int) -> None:  # one label's slice, all views (threads write disjoint slices)
        d = float(disparities[k])
        tmp = np.empty((h, w), np.float32)
        for du, dv, wv, shifter in shifters:
            cov = _zncc_against(ref, mu_a, inv_sd_a, shifter.shift(-d * du, -d * dv), radius, s2, tmp)
            if np.ndim(wv) or wv != 1.0:
                cov *= wv
            out[k] += cov  # the (weighted) sum of ZNCC over views

    run_strips(label, range(disparities.size), threads)
    # (1 - mean ZNCC) / 2, clipped against rounding (Cauchy-Schwarz bounds |ZNCC| by 1)
    if sample_weights is not None:
        out /= total
        np.clip(out, -1.0, 1.0, out=out)
        out *= np.float32(-0.5)
    else:
        np.clip(out, -total, total, out=out)
        out *= np.float32(-0.5 / total)
    out += np.float32(0.5)
    return out


def blend_zncc(c_mu: np.ndarray, c_zncc: np.ndarray, weight: float) -> np.ndarray:
    """``(1 - β) C_μ + β (median C_μ / median C_ZNCC) C_ZNCC`` (L, H, W) float32, β = ``weight``."""
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"ZNCC weight must lie in [0, 1], got {weight}")
    if c_mu.shape != c_zncc.shape:
        raise ValueError(f"C_μ {c_mu.shape} and C_ZNCC {c_zncc.shape} differ in shape")
    scale = float(np.median(c_mu)) / max(float(np.median(c_zncc)), 1e-9)
    return (np.float32(1.0 - weight) * c_mu + np.float32(weight * scale) * c_zncc).astype(np.float32)
