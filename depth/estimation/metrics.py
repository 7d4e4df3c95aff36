"""Disparity error metrics: the HCI benchmark's, and a wrinkle-fidelity score for skin.

HCI 4D light field benchmark (Honauer et al. 2016): a ``border``-pixel frame (15 px) is
excluded; ``MSE×100 = 100 · mean((gt - est)²)``; ``BadPix(t)`` = share of pixels with
``|gt - est| > t`` (t = 0.07, 0.03 px).

Wrinkle fidelity (ours): the Pearson correlation of the high-pass parts of estimate and truth,
``x - G_σ * x`` with a Gaussian of ``σ = 3`` px - what is left is the furrows, wrinkles and pores
(a few pixels wide), not the dome.  1 = every wrinkle in place with the right relative depth.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

__all__ = ["disparity_metrics", "high_pass", "wrinkle_fidelity", "wrinkle_depth_recovery"]


def high_pass(x: np.ndarray, sigma_px: float = 3.0) -> np.ndarray:
    """``x - gaussian(x, σ)`` (float64)."""
    x = np.asarray(x, dtype=np.float64)
    return x - ndimage.gaussian_filter(x, sigma_px, mode="reflect")


def wrinkle_fidelity(estimate: np.ndarray, truth: np.ndarray, border: int = 15, sigma_px: float = 3.0) -> float:
    """Correlation of the high-pass parts of ``estimate`` and ``truth`` inside the border."""
    inner = (slice(border, -border or None),) * 2
    a = high_pass(estimate, sigma_px)[inner].ravel()
    b = high_pass(truth, sigma_px)[inner].ravel()
    if a.std() == 0 or b.std() == 0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def wrinkle_depth_recovery(estimate: np.ndarray, truth: np.ndarray, border: int = 15, sigma_px: float = 4.0) -> float:
    """How much of the wrinkles' depth the estimate recovers: the least-squares gain of the
    estimate's high-pass part onto the truth's, ``<e, t> / <t, t>`` inside the border (1: full
    depth in the right place; 0.5: half as deep; lower also where the detail is misplaced).
    Correlation (:func:`wrinkle_fidelity`) says where the wrinkles are, this how deep."""
    inner = (slice(border, -border or None),) * 2
    e = high_pass(estimate, sigma_px)[inner].ravel()
    t = high_pass(truth, sigma_px)[inner].ravel()
    denominator = float(np.dot(t, t))
    return float(np.dot(e, t) / denominator) if denominator > 0 else 0.0


def disparity_metrics(estimate: np.ndarray, truth: np.ndarray, border: int = 15) -> dict[str, float]:
    """MSE×100, BadPix(0.07), BadPix(0.03) (HCI, ``border`` px excluded) and wrinkle fidelity."""
    estimate = np.asarray(estimate, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate shape {estimate.shape} != ground truth shape {truth.shape}")
    if min(truth.shape) <= 2 * border:
        raise ValueError(f"a {truth.shape} map has nothing left inside a {border}-px border")
    inner = (slice(border, -border or None),) * 2
    err = (estimate - truth)[inner]
    valid = np.isfinite(err)
    err = err[valid]
    return {
        "mse_x100": float(100.0 * np.mean(err**2)),
        "badpix_007": float(np.mean(np.abs(err) > 0.07)),
        "badpix_003": float(np.mean(np.abs(err) > 0.03)),
        "wrinkle_fidelity": wrinkle_fidelity(estimate, truth, border),
    }
