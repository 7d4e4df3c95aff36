"""Noise rejection of a heightfield before it is touched: white, correlated, or told per cell.

Depth estimates carry error; rendered as geometry it becomes force that the skin does not
have.  The depth pipeline's error is *not* white: it is correlated over a few cells (it comes
from matching windows and a regularised optimisation), so its power sits in the same band as
the skin's finer texture.  Three estimates of that error drive one Wiener filter:

* :func:`estimate_noise_std` -- white noise only (Immerkær 1996, the Laplacian-difference
  operator).  Kept for comparison (``denoise="white"``): it is blind to correlated error (on
  the bundled sample it sees 2.2 µm of an 11.1 µm error).
* :func:`estimate_noise_spectrum` -- a **spectral noise floor** that handles correlated error
  (the default without ``z_std_m``).  The radially averaged periodogram ``P(f)`` is fitted,
  in log power, by a power-law signal plus Gaussian-correlated noise,
  ``P(f) = A f^-beta + sigma^2 g_l(f)``, ``g_l(f) ∝ exp(-4 pi^2 l^2 f^2)`` (the spectrum of
  white noise through a Gaussian of ``l`` cells, normalised to unit variance; ``l = 0`` is
  white).  The fit is linear least squares in ``(log A, beta, log sigma^2)`` for each ``l``
  of a grid, the ``l`` with the smallest residual wins.  Skin's relief falls off as a power
  law towards fine scales; error of a few cells' correlation is a hump on that line, which
  is what the fit sees.
* the heightfield's own **per-cell uncertainty** ``z_std_m`` (when the ``.npz`` holds it):
  :func:`denoise_with_std`, a locally stationary Wiener filter.  The shape of the error's
  spectrum (its correlation length) comes from the fit above with its level fixed by
  ``z_std_m``; the filter is evaluated at a ladder of noise levels and each cell takes the
  result interpolated at its own ``z_std_m`` -- a cell that says it is clean (``z_std_m``
  near 0) keeps its height, a cell that says it is uncertain is smoothed as much as its
  uncertainty warrants.  The claim is first checked against the map's own spectrum
  (:func:`claim_scale`): it is scaled down to the added noise the spectrum can hold, since
  the rest of a depth estimate's error is relief it lost, which smoothing cannot restore.

The Wiener gain per spatial frequency is ``S / (S + N)`` with ``N`` the noise power at that
frequency and ``S = max(P - N_mean, 0)`` the signal power: the 2-D periodogram smoothed over
a few bins (not radially averaged: skin's furrows run in two directions) minus the mean noise.  It is the minimum-mean-square-error linear estimate for Gaussian signal and
noise, of the heights and (the filter being linear and shift-invariant) of their slopes too,
which is what the lateral force follows.  The map is mirrored to twice its size first so that
the FFT's periodic boundary adds no edge artefacts.

That global filter takes one signal spectrum for the whole map.  Given ``patch_cells``,
:func:`denoise_wiener` and :func:`denoise_with_std` use the locally adaptive filter of
:mod:`palpation.local_wiener` instead (the signal power estimated per patch of about 3 mm, the
same noise model); :mod:`palpation.surface` does so by default (``--denoise global`` keeps the
global one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

if TYPE_CHECKING:
    from palpation.local_wiener import ProgressBar

__all__ = ["NoiseSpectrum", "estimate_noise_std", "estimate_noise_spectrum", "denoise_wiener",
           "denoise_with_std", "claim_scale", "CORRELATION_GRID_CELLS"]

#: Correlation lengths (cells, standard deviation of the Gaussian) the spectral fit tries.
CORRELATION_GRID_CELLS = (0.0, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0)
#: Smoothing of the 2-D periodogram for the Wiener filter's signal power (FFT bins of the
#: mirrored map; chosen among 1, 2, 4 on the tuning surface, see force_quality.md).  ``None``:
#: the radially averaged periodogram of earlier versions.
SPECTRUM_SMOOTHING_BINS = 2.0
#: Noise levels of the ladder :func:`denoise_with_std` interpolates between (fractions of the
#: largest ``z_std_m``, geometric, plus 0).
_LADDER = (0.0, 1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)


@dataclass(frozen=True)
class NoiseSpectrum:
    """Estimated height error: ``std_m`` (1σ, unit of ``z``) correlated as a Gaussian of
    ``correlation_cells`` cells (0: white).  ``source`` says where it came from."""

    std_m: float
    correlation_cells: float
    source: str = "spectral fit"

    def power(self, radius_cyc_per_cell: np.ndarray, grid_radius: np.ndarray) -> np.ndarray:
        """Noise power at ``radius_cyc_per_cell`` in the periodogram's normalisation (white
        level = variance); ``grid_radius``: all the periodogram's frequencies (for the unit
        variance normalisation)."""
        return self.std_m ** 2 * _shape(radius_cyc_per_cell, self.correlation_cells, grid_radius)

    def as_dict(self) -> dict:
        """JSON-friendly description (metres, cells)."""
        return {"std_m": self.std_m, "correlation_cells": self.correlation_cells, "source": self.source}


def _shape(radius: np.ndarray, corr_cells: float, grid_radius: np.ndarray) -> np.ndarray:
    """Unit-variance spectral shape of white noise through a Gaussian of ``corr_cells``."""
    if corr_cells <= 0:
        return np.ones_like(radius)
    k = 4.0 * math.pi ** 2 * corr_cells ** 2
    return np.exp(-k * radius ** 2) / np.mean(np.exp(-k * grid_radius ** 2))


def estimate_noise_std(z: np.ndarray) -> float:
    """Standard deviation of *white* noise in ``z`` (same unit), Immerkær (1996).

    Convolves with the mask ``[[1,-2,1],[-2,4,-2],[1,-2,1]]`` (which cancels locally planar
    and quadratic structure) and uses ``sigma = sqrt(pi/2) / 6 * mean(|response|)``.
    """
    z = np.asarray(z, dtype=np.float64)
    if z.shape[0] < 3 or z.shape[1] < 3:
        return 0.0
    mask = np.array([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]])
    response = ndimage.convolve(z, mask, mode="reflect")[1:-1, 1:-1]
    return float(math.sqrt(math.pi / 2.0) / 6.0 * np.mean(np.abs(response)))


class _Spectrum:
    """The mirrored map's FFT, its periodogram and radial bins (computed once per map)."""

    def __init__(self, z: np.ndarray):
        self.shape = z.shape
        self.mean = float(z.mean())
        d = z - self.mean
        ext = np.block([[d, d[:, ::-1]], [d[::-1, :], d[::-1, ::-1]]])
        self.ext_shape = ext.shape
        self.fft = np.fft.rfft2(ext)
        power = np.abs(self.fft) ** 2 / ext.size  # white noise level = sigma^2
        fy = np.fft.fftfreq(ext.shape[0])[:, None]
        fx = np.fft.rfftfreq(ext.shape[1])[None, :]
        self.radius = np.sqrt(fy * fy + fx * fx)
        n_bins = int(max(8, min(64, min(ext.shape) // 4)))
        self.bins = np.minimum((self.radius / self.radius.max() * n_bins).astype(int), n_bins - 1)
        counts = np.bincount(self.bins.ravel(), minlength=n_bins)
        self.radial = np.bincount(self.bins.ravel(), weights=power.ravel(), minlength=n_bins) / np.maximum(counts, 1)
        centres = np.bincount(self.bins.ravel(), weights=self.radius.ravel(), minlength=n_bins)
        self.centres = centres / np.maximum(counts, 1)
        self.counts = counts
        self._smoothed: np.ndarray | None = None

    def smoothed_power(self) -> np.ndarray:
        """The 2-D periodogram smoothed by a Gaussian of :data:`SPECTRUM_SMOOTHING_BINS` bins
        (wrapping along the full axis, clamped along the half axis); cached."""
        if self._smoothed is None:
            power = np.abs(self.fft) ** 2 / (self.ext_shape[0] * self.ext_shape[1])
            self._smoothed = ndimage.gaussian_filter(power, SPECTRUM_SMOOTHING_BINS, mode=("wrap", "nearest"))
        return self._smoothed

    def filtered(self, gain: np.ndarray) -> np.ndarray:
        out = np.fft.irfft2(self.fft * gain, s=self.ext_shape)
        return out[: self.shape[0], : self.shape[1]] + self.mean


def _fit(spec: _Spectrum, fixed_std: float | None = None) -> NoiseSpectrum:
    """Power law + Gaussian-correlated noise fitted to the radial periodogram (log power)."""
    use = (spec.counts > 0) & (spec.centres >= 2.0 / min(spec.ext_shape)) & (spec.centres <= 0.5) & (spec.radial > 0)
    f, p = spec.centres[use], spec.radial[use]
    if f.size < 6:
        return NoiseSpectrum(0.0, 0.0)
    logp = np.log(p)
    best = (math.inf, 0.0, 0.0)
    for corr in CORRELATION_GRID_CELLS:
        shape = _shape(f, corr, spec.radius)
        if fixed_std is not None:
            candidates = [fixed_std ** 2]
        else:  # noise variance: a geometric scan, the power law fitted in closed form for each
            top = float(np.max(p / shape))
            candidates = [0.0] + list(top * np.logspace(-6, 0, 49))
        for var in candidates:
            noise = var * shape
            rest = p - noise
            ok = rest > 0.05 * p  # bins where the signal is measurable above the noise
            if ok.sum() < 4:
                continue
            # log(rest) = log A - beta log f on the usable bins
            x = np.log(f[ok])
            coef = np.polyfit(x, np.log(rest[ok]), 1)
            signal = np.exp(np.polyval(coef, np.log(f)))
            model = np.log(signal + noise)
            cost = float(np.mean((model - logp) ** 2))
            if cost < best[0]:
                best = (cost, corr, var)
    _, corr, var = best
    std = math.sqrt(var) if fixed_std is None else float(fixed_std)
    return NoiseSpectrum(std, corr if std > 0 else 0.0,
                         "spectral fit" if fixed_std is None else "z_std_m level, spectral-fit shape")


def estimate_noise_spectrum(z: np.ndarray) -> NoiseSpectrum:
    """Level and correlation length of the error in ``z`` (see the module docstring).

    Returns ``NoiseSpectrum(0, 0)`` for maps too small to fit (under 12 cells a side).
    """
    z = np.asarray(z, dtype=np.float64)
    if min(z.shape) < 12:
        return NoiseSpectrum(0.0, 0.0)
    return _fit(_Spectrum(z))


def _gain(spec: _Spectrum, noise: NoiseSpectrum, mean_noise: NoiseSpectrum | None = None) -> np.ndarray:
    """Wiener gain per FFT bin for ``noise``; the signal power is the observed power, smoothed
    over :data:`SPECTRUM_SMOOTHING_BINS` bins in 2-D (skin is anisotropic: furrows run in two
    directions, and a radial average would spread their power over every direction), minus
    ``mean_noise`` (default ``noise``)."""
    mean_noise = mean_noise or noise
    if SPECTRUM_SMOOTHING_BINS is None:  # radial average
        signal = np.maximum(spec.radial - mean_noise.power(spec.centres, spec.radius), 0.0)[spec.bins]
    else:
        signal = np.maximum(spec.smoothed_power() - mean_noise.power(spec.radius, spec.radius), 0.0)
    n = noise.power(spec.radius, spec.radius)
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = np.where(signal + n > 0, signal / (signal + n), 1.0)
    return gain


def denoise_wiener(z: np.ndarray, noise: NoiseSpectrum | float | None = None,
                   patch_cells: int | None = None, pilot: str = "threshold",
                   progress: ProgressBar | None = None) -> np.ndarray:
    """Wiener filter of a height map (float64, unit of ``z``).

    ``noise``: a :class:`NoiseSpectrum`, a white-noise standard deviation, or ``None`` for
    the spectral estimate of :func:`estimate_noise_spectrum`.  ``patch_cells``: the locally
    adaptive filter of :mod:`palpation.local_wiener` with patches of that side (cells);
    ``None``: one Wiener filter for the whole map.  ``pilot``: the local filter's first stage,
    ``"threshold"`` or ``"learned"`` (:data:`palpation.local_wiener.PILOTS`; the learned one
    takes the estimated level as every cell's sigma).  ``progress``: a ``tqdm`` bar the locally
    adaptive filter announces its steps to and advances (:func:`palpation.local_wiener.pass_steps`).
    """
    z = np.asarray(z, dtype=np.float64)
    _check_pilot(pilot)
    if noise is None:
        noise = estimate_noise_spectrum(z)
    elif not isinstance(noise, NoiseSpectrum):
        noise = NoiseSpectrum(float(noise), 0.0, "given (white)")
    if not noise.std_m > 0:
        return z.copy()
    if patch_cells is not None:
        from palpation.local_wiener import announce_steps, denoise_local, pass_steps

        announce_steps(progress, 2 * pass_steps(z.shape, patch_cells))
        return denoise_local(z, noise.std_m, noise.correlation_cells, patch_cells, pilot=pilot, progress=progress)
    spec = _Spectrum(z)
    return spec.filtered(_gain(spec, noise))


def _check_pilot(pilot: str) -> None:
    from palpation.local_wiener import PILOTS

    if pilot not in PILOTS:
        raise ValueError(f"pilot must be one of {', '.join(PILOTS)}, got {pilot!r}")


def claim_scale(z: np.ndarray, z_std_m: np.ndarray) -> float:
    """How much of the claimed error a Wiener filter may remove: ``min(1, sigma_fit / rms(z_std_m))``.

    A Wiener filter removes error that is *added* to the skin, independent of it.  A depth
    estimate's 1σ also counts relief it lost (matching windows and regularisation flatten fine
    texture: on the bundled sample's camera the estimate keeps 10-30 % of the truth's slopes,
    ``reports/end_to_end.md``), which is missing signal, not noise on top of it: smoothing
    cannot bring it back and only removes the texture that is left.  The spectrum of ``z``
    bounds the added part -- no more noise than :func:`estimate_noise_spectrum` finds can lie
    in it -- so the claim is scaled down to that where it says more.  1.0 when the claim is
    zero or the map too small to fit.
    """
    std = np.asarray(z_std_m, dtype=np.float64)
    rms = float(np.sqrt(np.mean(std ** 2))) if std.size else 0.0
    if not rms > 0 or min(np.shape(z)) < 12:
        return 1.0
    return min(1.0, estimate_noise_spectrum(z).std_m / rms)


def denoise_with_std(z: np.ndarray, z_std_m: np.ndarray, correlation_cells: float | None = None,
                     check_claim: bool = True, patch_cells: int | None = None,
                     pilot: str = "threshold",
                     progress: ProgressBar | None = None) -> np.ndarray:
    """Locally stationary Wiener filter driven by each cell's 1σ uncertainty ``z_std_m``.

    ``correlation_cells``: the error's correlation length; ``None`` fits it to the spectrum
    with the level fixed at the rms of ``z_std_m``.  ``check_claim``: scale ``z_std_m`` by
    :func:`claim_scale` first (a claim of more added noise than the spectrum holds is the
    estimate's lost relief, which smoothing cannot restore); ``False`` takes it as it is.
    The filter is evaluated at the levels ``_LADDER x max(z_std_m)`` and each cell
    interpolates linearly between the two that bracket its own ``z_std_m``; a cell with
    ``z_std_m = 0`` keeps its height exactly (only the levels some cell needs are evaluated).
    ``patch_cells``: each level filtered by the locally adaptive filter of
    :mod:`palpation.local_wiener` (patches of that side); ``None``: the global Wiener filter.
    ``pilot``: the local filter's first stage, ``"threshold"`` or ``"learned"``; the learned one
    is computed once, with the (checked) ``z_std_m`` as its noise map, and serves every level.
    ``progress``: a ``tqdm`` bar; the locally adaptive filter's steps of every level needed are
    announced to it at once, then advanced.
    """
    z = np.asarray(z, dtype=np.float64)
    _check_pilot(pilot)
    std = np.asarray(z_std_m, dtype=np.float64)
    top = float(std.max()) if std.size else 0.0
    if not top > 0 or min(z.shape) < 4:
        return z.copy()
    if check_claim:
        scale = claim_scale(z, std)
        std, top = std * scale, top * scale
        if not top > 0:
            return z.copy()
    spec = _Spectrum(z)
    rms = float(np.sqrt(np.mean(std ** 2)))
    corr = _fit(spec, fixed_std=rms).correlation_cells if correlation_cells is None else float(correlation_cells)
    mean_noise = NoiseSpectrum(rms, corr, "z_std_m")
    levels = np.array(_LADDER) * top
    out = np.empty_like(z)
    position = np.interp(std, levels, np.arange(len(levels)))
    lower = np.floor(position).astype(int)
    frac = position - lower
    needed = set(np.unique(lower).tolist()) | {k + 1 for k in np.unique(lower[frac > 0]).tolist()}
    if patch_cells is not None:
        from palpation.local_wiener import announce_steps, denoise_local, pass_steps

        passes = len(needed - {0}) * (1 if pilot == "learned" else 2) + (pilot == "learned")
        announce_steps(progress, passes * pass_steps(z.shape, patch_cells))
        if pilot == "learned":  # one threshold pass and the network, then one Wiener pass per level
            from palpation.learned_pilot import learned_pilot

            pilot = learned_pilot(z, std, corr, patch_cells, progress=progress)

    def filtered(k: int) -> np.ndarray:
        if k == 0 or k not in needed:
            return z
        if patch_cells is not None:
            return denoise_local(z, float(levels[k]), corr, patch_cells, pilot=pilot, progress=progress)
        return spec.filtered(_gain(spec, NoiseSpectrum(float(levels[k]), corr), mean_noise))

    previous = z
    for k in range(len(levels)):
        current = filtered(k)
        if k > 0:
            sel = lower == k - 1
            out[sel] = previous[sel] * (1.0 - frac[sel]) + current[sel] * frac[sel]
        previous = current
    sel = lower >= len(levels) - 1
    out[sel] = previous[sel]
    return out
