"""Cast shadows: pixels that are dark and have no texture above the noise stop voting, and are filled.

Under a grazing light the slopes facing away from it lie in attached and cast shadow a few grey
levels above black.  The shadow is on the skin and moves with it (every view sees it at the
same surface point), so it is not a matching error; what it takes away is the *texture*: inside
it no window has contrast above the sensor noise, each cost curve over the labels is noise, and
its minimum wanders.  Eq. 12's smoothness fills such a pixel from its neighbours only to a
constant (an L1 term on first differences), which on a dome's far slope - the slope goes on
falling into the shadow - leaves a smooth bias along the steepest part.

:func:`shadow_confidence` (the shadow mask, soft): a weight in [0, 1] per centre-view pixel,
``1 - darkness x (1 - texture)``, with

* ``darkness``: 1 where the centre view's grey, low-passed (Gaussian, 2 px), is below
  ``dark_level`` of its median, falling linearly to 0 at ``dark_soft`` times that level - only
  shadows are touched, never a faint but lit texture (diffuse light, a flash);
* ``texture``: the local standard deviation of the grey values (a box of half-width
  ``radius_px``) with the noise's share removed, ``sqrt(max(var - σ², 0))``, in units of σ,
  mapped from 0 at ``snr_zero`` to 1 at ``snr_full``; σ is the noise *of the shadow*
  (Immerkær's operator, median over the dark pixels, floored at 8-bit quantisation): sensor
  noise grows with the signal, so the light field's global σ is several times too large there.

Cast shadows are consistent across views by construction (they lie on the skin), so the mask
is taken in the centre view only.

:func:`fill_from_confident` then replaces the disparity of the low-weight pixels by a
*first-order* normalised convolution of the map (Knutsson & Westin 1993) weighted by the same
confidence (``2w - 1`` clipped to [0, 1]: pixels below one half do not steer it): at each pixel
the weighted least-squares plane through the confident disparities around it, at the smallest
Gaussian scale (4, 8, 16, ... px, up to an eighth of the view) whose window holds enough
confident weight; the result is blended as ``w d + (1 - w) d_plane``.  A plane continues a
slope into the shadow where a constant (Eq. 12's fill, a zeroth-order fill) flattens it.
Pixels of weight 1 are never changed, so light fields without shadows keep their map bit for
bit.

:func:`apply_data_confidence` (optional, ``DepthConfig.shadow_graph_cut``) also scales each
pixel's cost curve by the weight for the graph cut, so that low-weight pixels vote less against
Eq. 12's smoothness.
"""

from __future__ import annotations

import cv2
import numpy as np

from depth.estimation.channels import channel_mean
from depth.estimation.guided import box_mean
from depth.estimation.photometric import IMMERKAER_MAD, QUANTISATION_SIGMA, immerkaer_response

__all__ = ["shadow_confidence", "fill_from_confident", "apply_data_confidence"]

#: The smallest σ a shadow is granted: the quantisation noise of 8-bit data.
MIN_SIGMA = QUANTISATION_SIGMA
#: Fewest dark pixels for the shadow's own noise estimate (else the global σ is used).
MIN_DARK_PIXELS = 64


def _grey(view: np.ndarray) -> np.ndarray:
    grey = np.asarray(view, np.float32)
    return np.ascontiguousarray(channel_mean(grey) if grey.ndim == 3 else grey, dtype=np.float32)


def shadow_confidence(view: np.ndarray, sigma: float, dark_level: float = 0.25, dark_soft: float = 2.0,
                      radius_px: int = 2, snr_zero: float = 0.5, snr_full: float = 2.0
                      ) -> tuple[np.ndarray, float]:
    """(H, W) float32 weights in [0, 1] (1: the data term can be trusted) and the shadow's noise σ.

    ``view`` (H, W[, C]) the centre view, intensities in [0, 1]; ``sigma`` the light field's noise
    σ (used where too few pixels are dark to measure the shadow's own); ``dark_level`` share of
    the median grey below which a pixel is dark, ``dark_soft`` the factor over it where darkness
    reaches 0; ``radius_px``, ``snr_zero``, ``snr_full`` the texture measure (module docstring).
    """
    if not sigma > 0:
        raise ValueError(f"shadow_confidence: sigma must be > 0, got {sigma!r}")
    if int(radius_px) < 1:
        raise ValueError(f"shadow_confidence: radius_px must be >= 1, got {radius_px!r}")
    if not 0 <= snr_zero < snr_full:
        raise ValueError(f"shadow_confidence: need 0 <= snr_zero < snr_full, got {snr_zero!r}, {snr_full!r}")
    if not (0 < dark_level < 1 and dark_soft > 1):
        raise ValueError(f"shadow_confidence: need 0 < dark_level < 1 and dark_soft > 1, "
                         f"got {dark_level!r}, {dark_soft!r}")
    grey = _grey(view)
    level = dark_level * float(np.median(grey))
    low = cv2.GaussianBlur(grey, (0, 0), 2.0, borderType=cv2.BORDER_REFLECT)
    darkness = np.clip((dark_soft * level - low) / max((dark_soft - 1.0) * level, 1e-9), 0.0, 1.0)
    dark = darkness > 0.5
    if not dark.any():
        return np.ones(grey.shape, np.float32), float(sigma)
    shadow_sigma = float(sigma)
    if int(dark.sum()) >= MIN_DARK_PIXELS:
        shadow_sigma = max(float(np.median(immerkaer_response(grey)[dark])) / IMMERKAER_MAD, MIN_SIGMA)
    mean = box_mean(grey, radius_px)
    mean_sq = box_mean(grey * grey, radius_px)
    var = np.maximum(mean_sq - mean * mean, 0.0)
    s = np.float32(shadow_sigma)
    snr = np.sqrt(np.maximum(var - s * s, 0.0)) / s
    texture = np.clip((snr - snr_zero) / (snr_full - snr_zero), 0.0, 1.0)
    return (1.0 - darkness * (1.0 - texture)).astype(np.float32), shadow_sigma


#: Certainty below which a window is taken to hold no confident pixel (its plane is undefined).
_UNDEFINED_CERTAINTY = 1e-6


def _plane_fit(disparity: np.ndarray, weight: np.ndarray, sigma_px: float) -> tuple[np.ndarray, np.ndarray]:
    """First-order normalised convolution: the weighted LS plane's value at each pixel, and the
    window's confident weight as a share of a fully confident window (certainty).

    Every scale is computed on the maps area-downsampled to a 2 px scale and the results
    interpolated back (bilinear): the plane's value is as smooth as its window.  Where the window
    holds no confident weight at all the value is NaN (undefined, not 0), and the interpolation
    back is normalised by the defined share, so an undefined window never leaks into its neighbours.
    """
    h, w = disparity.shape
    factor = max(1, int(sigma_px // 2))
    c = weight.astype(np.float32)
    cd = c * disparity.astype(np.float32)
    if factor > 1:
        size = (max(w // factor, 1), max(h // factor, 1))
        c, cd = cv2.resize(c, size, interpolation=cv2.INTER_AREA), cv2.resize(cd, size, interpolation=cv2.INTER_AREA)
    sigma = sigma_px / factor
    r = int(np.ceil(3 * sigma))
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    k0, k1, k2 = g, g * x, g * x * x

    c, cd = c.astype(np.float64), cd.astype(np.float64)

    def corr(image: np.ndarray, kx: np.ndarray, ky: np.ndarray) -> np.ndarray:
        return cv2.sepFilter2D(image, cv2.CV_64F, kx, ky, borderType=cv2.BORDER_CONSTANT)

    s00, s10, s01 = corr(c, k0, k0), corr(c, k1, k0), corr(c, k0, k1)
    s20, s11, s02 = corr(c, k2, k0), corr(c, k1, k1), corr(c, k0, k2)
    t0, t1, t2 = corr(cd, k0, k0), corr(cd, k1, k0), corr(cd, k0, k1)
    # the plane's offset by Cramer's rule on the symmetric 3x3 normal equations
    m11 = s20 * s02 - s11 * s11
    m12 = s10 * s02 - s11 * s01
    m13 = s10 * s11 - s20 * s01
    det = s00 * m11 - s10 * m12 + s01 * m13
    num = t0 * m11 - t1 * m12 + t2 * m13
    tiny = 1e-12 * np.maximum(s00, 1e-30) ** 3
    mean = t0 / np.maximum(s00, 1e-30)
    value = np.where(np.abs(det) > tiny, num / np.where(np.abs(det) > tiny, det, 1.0), mean)
    certainty = s00 / float(g.sum()) ** 2
    defined = certainty > _UNDEFINED_CERTAINTY
    value = np.where(defined, value, 0.0)
    if factor > 1:
        share = cv2.resize(defined.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        value = cv2.resize(value.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        certainty = cv2.resize(certainty.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        defined = share > 0.999
        partly = (share > _UNDEFINED_CERTAINTY) & ~defined  # an interpolation across an undefined window's edge
        value = np.where(partly, value / np.maximum(share, _UNDEFINED_CERTAINTY), value)
        defined = defined | partly
    return np.where(defined, value, np.nan).astype(np.float64), certainty


def fill_from_confident(disparity: np.ndarray, weight: np.ndarray, min_certainty: float = 0.3,
                        first_sigma_px: float = 4.0, max_scale_share: float = 0.125) -> np.ndarray:
    """``weight · d + (1 - weight) · plane`` where ``weight`` < 1 (module docstring); (H, W) float32.

    ``disparity`` (H, W) px; ``weight`` (H, W) in [0, 1]; the plane is fitted at Gaussian scales
    ``first_sigma_px · 2^k`` (up to ``max_scale_share`` of the view's smaller side) and each pixel
    takes the smallest scale at which the confident weight in its window is at least
    ``min_certainty`` of a full window's (the largest scale where none is).
    """
    if not first_sigma_px > 0 or not max_scale_share > 0 or not 0 < min_certainty <= 1:
        raise ValueError(f"fill_from_confident: need first_sigma_px > 0, max_scale_share > 0 and 0 < min_certainty "
                         f"<= 1, got {first_sigma_px!r}, {max_scale_share!r}, {min_certainty!r}")
    disparity = np.asarray(disparity, np.float32)
    weight = np.asarray(weight, np.float32)
    if weight.shape != disparity.shape:
        raise ValueError(f"fill_from_confident: weight shape {weight.shape} differs from the map's {disparity.shape}")
    need = weight < 1.0
    if not need.any():
        return disparity.copy()
    d64 = disparity.astype(np.float64)
    fit_weight = np.clip(2.0 * weight - 1.0, 0.0, 1.0)  # pixels below one half (out of ζ) do not steer the plane
    if not float(fit_weight.max()) > 0:
        return disparity.copy()  # nothing confident to fill from
    plane = d64.copy()
    todo = need.copy()
    sigma = float(first_sigma_px)
    limit = max(first_sigma_px, min(disparity.shape) * max_scale_share)
    while todo.any():
        value, certainty = _plane_fit(d64, fit_weight, sigma)
        last = sigma * 2 > limit
        take = todo & ((certainty >= min_certainty) | last) & np.isfinite(value)
        plane[take] = value[take]  # no confident pixel within the widest window: the map stays as it is
        todo &= ~take
        if last:
            break
        sigma *= 2
    out = weight * disparity + (1.0 - weight) * plane.astype(np.float32)
    return np.where(need, out, disparity).astype(np.float32)


def apply_data_confidence(volume: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """``volume`` (L, H, W) with each pixel's cost curve scaled by ``confidence`` (H, W): a new array.

    A weight of 1 leaves the curve as it is; 0 makes it flat (the pixel's label is then Eq. 12's
    smoothness alone).  Costs are non-negative, so scaling about zero keeps each pixel's minimum,
    its peak ratio and its parabola; only the balance against the smoothness term moves.
    """
    if confidence.shape != volume.shape[1:]:
        raise ValueError(f"apply_data_confidence: confidence shape {confidence.shape} does not match the "
                         f"volume's pixels {volume.shape[1:]}")
    return np.multiply(volume, np.asarray(confidence, np.float32)[None], dtype=np.float32)
