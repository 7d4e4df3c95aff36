"""Intrinsic decomposition (Eq. 3 of Ko et al. 2018) and the classic baselines of its Table 1.

All methods work on the value channel V = max(R, G, B) of HSV and put the result back with the
view's hue and saturation (:func:`on_value_channel`), so they change brightness and texture
contrast, never colour.  Views are float32 (N, H, W, 3) in [0, 1].

* :func:`intrinsic_decomposition` - the weighted variational model the paper uses (its [34],
  Fu et al. 2016) in the log domain: ``s = log V = r + l`` with reflectance ``r <= 0`` and
  illumination ``l >= s``, minimising (Eq. 3, weighted)::

      E(r, l) = ||r + l - s||^2 + lambda_r ||R . grad r||_1 + lambda_l ||L . grad l||^2

  where ``R = exp(r)``, ``L = exp(l)`` are the weights of the previous outer iteration.  Each
  outer iteration alternates an r-step (split Bregman: FFT solve + shrinkage) and an l-step
  (weighted quadratic, solved by conjugate gradients preconditioned with the FFT inverse of
  its constant-weight version), then projects onto the constraints.  The energy of every outer
  iteration is returned so that it can be checked.

The classic baselines of Table 1 are in :mod:`depth.illumination.baselines`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from depth.estimation.channels import channel_max

__all__ = ["Decomposition", "intrinsic_decomposition", "reflectance_views", "on_value_channel", "check_views"]

_EPS = 1.0 / 512.0


def check_views(views: np.ndarray, what: str = "views") -> np.ndarray:
    """Validate (N, H, W, 3) float data in [0, 1] (small excursions clipped); return float32."""
    arr = np.asarray(views)
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValueError(f"{what} must have shape (N, H, W, 3) (RGB), got {arr.shape}")
    if min(arr.shape[1:3]) < 2:
        raise ValueError(f"{what} are too small: {arr.shape[1:3]}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"{what} must be float in [0, 1], got dtype {arr.dtype} (convert with to_unit_float)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} contain {int(np.count_nonzero(~np.isfinite(arr)))} NaN or infinite values")
    if arr.min() < -1e-3 or arr.max() > 1 + 1e-3:
        raise ValueError(f"{what} must lie in [0, 1], got [{arr.min():.4g}, {arr.max():.4g}]")
    return np.clip(arr, 0.0, 1.0).astype(np.float32)


def on_value_channel(views: np.ndarray, new_value: np.ndarray) -> np.ndarray:
    """Replace V = max(R, G, B) of each view by ``new_value`` (N, H, W) in [0, 1], keeping H and S.

    Equivalent to an HSV round trip: RGB scales by ``new / V`` (grey where V = 0).
    """
    v = channel_max(views)
    new_value = np.clip(new_value, 0.0, 1.0)
    scale = np.where(v > 1e-6, new_value / np.maximum(v, 1e-6), 0.0)[..., None]
    out = np.where((v > 1e-6)[..., None], views * scale, new_value[..., None])
    return np.clip(out, 0.0, 1.0).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Weighted variational intrinsic decomposition (Eq. 3)


@dataclass(frozen=True)
class Decomposition:
    """Result of :func:`intrinsic_decomposition`: logs ``r`` (<= 0) and ``l`` (>= s), the input
    log ``s``, and the energy after each outer iteration (index 0: the initial estimate).

    ``energy_start[k]`` is the energy at the start of outer iteration k + 1 with the weights
    that iteration uses, so ``energy[k + 1] <= energy_start[k]`` (each iteration descends).
    """

    r: np.ndarray
    l: np.ndarray  # noqa: E741 - the paper's name
    s: np.ndarray
    energy: list[float]
    energy_start: list[float]
    iterations: int

    @property
    def reflectance(self) -> np.ndarray:
        return np.exp(self.r)

    @property
    def illumination(self) -> np.ndarray:
        return np.exp(self.l)


def _grad(u: np.ndarray) -> np.ndarray:
    """Periodic forward differences, (2, H, W): (d/dy, d/dx)."""
    return np.stack([np.roll(u, -1, 0) - u, np.roll(u, -1, 1) - u])


def _grad_t(p: np.ndarray) -> np.ndarray:
    """Adjoint of :func:`_grad` (minus the divergence)."""
    return (np.roll(p[0], 1, 0) - p[0]) + (np.roll(p[1], 1, 1) - p[1])


def _laplace_symbol(shape: tuple[int, int]) -> np.ndarray:
    """Fourier symbol of grad^T grad for periodic forward differences."""
    ky = 2 - 2 * np.cos(2 * np.pi * np.fft.fftfreq(shape[0]))
    kx = 2 - 2 * np.cos(2 * np.pi * np.fft.rfftfreq(shape[1]))
    return ky[:, None] + kx[None, :]


def decomposition_energy(r: np.ndarray, l: np.ndarray, s: np.ndarray, lambda_r: float, lambda_l: float,  # noqa: E741
                         w_r: np.ndarray, w_l: np.ndarray) -> float:
    """E(r, l) of Eq. 3 (weighted) per pixel, for given weights ``w_r`` (= R) and ``w_l`` (= L)."""
    gr, gl = _grad(r), _grad(l)
    e = (np.sum((r + l - s) ** 2) + lambda_r * np.sum(w_r * np.abs(gr))
         + lambda_l * np.sum((w_l * gl) ** 2))
    return float(e / s.size)


def intrinsic_decomposition(value: np.ndarray, lambda_r: float = 0.01, lambda_l: float = 0.1,
                            bregman: float = 1.0, iterations: int = 15, tol: float = 1e-3,
                            inner: int = 3, cg_iterations: int = 10, init_sigma_px: float = 8.0,
                            ) -> Decomposition:
    """Weighted variational decomposition of one value channel (Eq. 3; Fu et al. 2016).

    Parameters
    ----------
    value : (H, W) float in [0, 1]
        The HSV value channel S of the view (clipped below at 1/512 before the log).
    lambda_r : float
        Weight of the reflectance's weighted total variation (Eq. 3's lambda_2; Fu: c1 = 0.01).
    lambda_l : float
        Weight of the illumination's weighted smoothness (Eq. 3's lambda_1; Fu: c2 = 0.1).
        Fu's constants are kept: on a checkerboard under a 3.8x ramp they recover the 2:1
        reflectance ratio within 2 % (larger lambda_l pushes the ramp into r, see the tests).
    bregman : float
        Split-Bregman penalty of the r-step (Fu: lambda = 1).
    iterations, tol : int, float
        Outer iterations at most, and the stopping tolerance on the relative change of r and l
        (Fu: 15 and 1e-3).
    inner, cg_iterations : int
        Bregman sweeps of each r-step and conjugate-gradient steps of each l-step (warm-started
        from the previous l).  Cheaper settings stop early on the tolerance before the energy
        is low: on a 384 px view (1, 3) reaches E = 8.8e-4 in 0.66 s, (3, 10) 7.7e-4 in 1.2 s
        (40 iterations: 7.3e-4).
    init_sigma_px : float
        Initial illumination: Gaussian-smoothed upper envelope of s (max filter of 2 sigma).

    Returns
    -------
    Decomposition
        ``r = s - l`` (the paper's ``R = exp(log S - log L)``: the TV-regularised iterate only
        steers ``l``), so ``r <= 0`` and ``l >= s`` hold exactly on return; ``energy[k]`` is E after iteration k
        evaluated with the weights that iteration used (weights are lagged one iteration, as
        in Fu et al.; a block step that would raise E for the current weights is rejected).
    """
    v = np.asarray(value, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"value must be a 2-D channel, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("value channel contains NaN or infinite values")
    for name, x in (("lambda_r", lambda_r), ("lambda_l", lambda_l), ("bregman", bregman)):
        if not x > 0:
            raise ValueError(f"{name} must be positive, got {x!r}")
    s = np.log(np.clip(v, _EPS, 1.0))
    size = max(3, int(2 * init_sigma_px) | 1)
    l = np.maximum(ndimage.gaussian_filter(ndimage.maximum_filter(s, size=size), init_sigma_px), s)  # noqa: E741
    r = np.minimum(s - l, 0.0)
    lap = _laplace_symbol(s.shape)
    d = _grad(r)
    b = np.zeros_like(d)
    w_r, w_l = np.exp(r), np.exp(l)
    energy = [decomposition_energy(r, l, s, lambda_r, lambda_l, w_r, w_l)]
    energy_start: list[float] = []
    done = 0
    for it in range(iterations):
        w_r, w_l = np.exp(r), np.exp(l)
        r_old, l_old = r, l

        def e(r_: np.ndarray, l_: np.ndarray) -> float:
            return decomposition_energy(r_, l_, s, lambda_r, lambda_l, w_r, w_l)

        start = e(r, l)
        energy_start.append(start)
        # r-step: min ||r - (s - l)||^2 + lambda_r ||w_r grad r||_1 by split Bregman (d = grad r).
        ft = np.fft.rfft2(s - l)
        r_new = r
        for _ in range(inner):
            rhs = ft + bregman * np.fft.rfft2(_grad_t(d - b))
            r_new = np.fft.irfft2(rhs / (1.0 + bregman * lap), s=s.shape)
            z = _grad(r_new) + b
            d = np.sign(z) * np.maximum(np.abs(z) - lambda_r * w_r / (2.0 * bregman), 0.0)
            b = z - d
        r_new = np.minimum(r_new, 0.0)
        current = e(r_new, l)
        if current <= start:  # safeguard: a step that does not lower E (fixed weights) is rejected
            r = r_new
        else:
            current = start
        # l-step: (1 + lambda_l grad^T W grad) l = s - r, W = w_l^2, by FFT-preconditioned CG.
        l_new = np.maximum(_weighted_smooth(s - r, lambda_l * w_l**2, lap, l, cg_iterations), s)
        after = e(r, l_new)
        if after <= current:
            l = l_new  # noqa: E741
        else:
            after = current
        energy.append(after)
        done = it + 1
        change = (np.linalg.norm(r - r_old) + np.linalg.norm(l - l_old)) / (np.linalg.norm(s) + 1e-12)
        if change < tol:
            break
    # Sec. 3.2: "R = exp(log S - log L), rather than directly estimating" - the directly
    # estimated r is too smooth, so the returned r is s - l (<= 0 since l >= s).
    r = np.minimum(s - l, 0.0)
    return Decomposition(r=r, l=l, s=s, energy=energy, energy_start=energy_start, iterations=done)


def _weighted_smooth(t: np.ndarray, weight: np.ndarray, lap: np.ndarray, x0: np.ndarray, iters: int) -> np.ndarray:
    """Solve (I + grad^T diag(weight) grad) x = t by PCG; preconditioner: FFT with mean weight."""
    def apply(x: np.ndarray) -> np.ndarray:
        return x + _grad_t(weight[None] * _grad(x))

    mean_w = float(weight.mean())

    def precond(x: np.ndarray) -> np.ndarray:
        return np.fft.irfft2(np.fft.rfft2(x) / (1.0 + mean_w * lap), s=x.shape)

    x = x0.copy()
    res = t - apply(x)
    z = precond(res)
    p = z.copy()
    rz = float(np.sum(res * z))
    for _ in range(iters):
        if rz <= 1e-20:
            break
        ap = apply(p)
        alpha = rz / float(np.sum(p * ap))
        x += alpha * p
        res -= alpha * ap
        z = precond(res)
        rz_new = float(np.sum(res * z))
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x


def reflectance_views(views: np.ndarray, shared_illumination: bool = False, **options) -> np.ndarray:
    """The ``"reflectance"`` method: each view's V replaced by its reflectance ``exp(r)``.

    ``shared_illumination`` (for the views of one light field, which see the same smooth
    lighting up to sub-pixel shifts): decompose only the middle view (the centre view of a
    flattened U x V grid) and use its illumination for every view, ``l_k = max(l_c, s_k)`` so
    that ``l >= s`` still holds; one decomposition instead of U x V, and the same illumination
    for all views.  ``options`` go to :func:`intrinsic_decomposition`.
    """
    views = check_views(views)
    value = channel_max(views)
    if shared_illumination and len(views) > 1:
        l_centre = intrinsic_decomposition(value[len(views) // 2], **options).l
        s = np.log(np.clip(value.astype(np.float64), _EPS, 1.0))
        new_v = np.exp(s - np.maximum(l_centre[None], s))
    else:
        new_v = np.stack([intrinsic_decomposition(v, **options).reflectance for v in value])
    return on_value_channel(views, new_v.astype(np.float32))
