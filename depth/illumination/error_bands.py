"""Where an illumination method's error is: per frequency band and per kind of light (issue 11).

The exposure-fitted PSNR (:func:`depth.illumination.image_metrics.fitted_psnr`) of a method says
how far its output is from the reference; this module says *where*:

* **band split** - an image is the sum of difference-of-Gaussian bands
  ``x = (x - G_1 x) + (G_1 x - G_2 x) + (G_2 x - G_4 x) + (G_4 x - G_8 x) + G_8 x``
  (:data:`SIGMAS_PX`, Gaussian sigmas in px; the finest band holds the pixel-scale texture and
  noise, the coarsest the shading of the whole view: falloff, vignetting, hot spots);
* **band oracle** - for each band, the fitted PSNR after the method's band is replaced by the
  reference's (:func:`band_oracle_gains`): the dB that a perfect job in that band alone would
  add.  The band with the largest oracle gain is where the error is;
* **by light** - fitted PSNR per kind of key light (directional, grazing, flash), so that what
  the method fails to remove (cast shadows of a grazing light, a flash's sheen) shows.

Used by ``python -m depth.bench.illumination_errors``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy import ndimage

from depth.illumination.image_metrics import fitted_psnr

__all__ = ["SIGMAS_PX", "band_labels", "split_bands", "band_oracle_gains", "mean_fitted_psnr"]

#: Gaussian sigmas (px) between the bands, fine to coarse.
SIGMAS_PX: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)


def band_labels(sigmas_px: Sequence[float] = SIGMAS_PX) -> list[str]:
    """``["<1 px", "1-2 px", ..., ">8 px"]``: the bands' scales as Gaussian sigmas."""
    s = list(sigmas_px)
    return [f"<{s[0]:g} px"] + [f"{a:g}-{b:g} px" for a, b in zip(s, s[1:])] + [f">{s[-1]:g} px"]


def split_bands(images: np.ndarray, sigmas_px: Sequence[float] = SIGMAS_PX) -> list[np.ndarray]:
    """Difference-of-Gaussian bands of images (N, H, W, C), fine to coarse; they sum to the images."""
    x = np.asarray(images, dtype=np.float64)
    if x.ndim != 4:
        raise ValueError(f"images must have shape (N, H, W, C), got {x.shape}")
    bands, previous = [], x
    for s in sigmas_px:
        low = ndimage.gaussian_filter(x, (0, s, s, 0), mode="reflect")
        bands.append(previous - low)
        previous = low
    bands.append(previous)
    return bands


def mean_fitted_psnr(outputs: np.ndarray, references: np.ndarray) -> float:
    """Mean over images of the exposure-fitted PSNR (dB); outputs are clipped to [0, 1] first."""
    return float(np.mean([fitted_psnr(np.clip(o, 0.0, 1.0), r) for o, r in zip(outputs, references)]))


def band_oracle_gains(outputs: np.ndarray, references: np.ndarray,
                      sigmas_px: Sequence[float] = SIGMAS_PX) -> dict[str, float]:
    """Fitted-PSNR gain (dB) from replacing each band of ``outputs`` by that of ``references``."""
    if np.shape(outputs) != np.shape(references):
        raise ValueError(f"outputs {np.shape(outputs)} and references {np.shape(references)} differ in shape")
    base = mean_fitted_psnr(outputs, references)
    ob, rb = split_bands(outputs, sigmas_px), split_bands(references, sigmas_px)
    out = np.asarray(outputs, dtype=np.float64)
    return {label: mean_fitted_psnr(out - o + r, references) - base
            for label, o, r in zip(band_labels(sigmas_px), ob, rb)}
