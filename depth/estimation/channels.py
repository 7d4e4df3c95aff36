"""Per-pixel reductions over the colour channels of views, as plane-wise operations.

NumPy reduces over a short last axis (``views.max(axis=-1)`` on (..., H, W, 3) float32) one
element at a time; the same result as two element-wise operations over the channel planes is
faster (measured on a 9×9×380²×3 light field on the shared machine: 0.16 s against 0.55 s for
the maximum, 0.12 s against 0.19 s for the mean).  Both functions return exactly what
``max(axis=-1)`` / ``mean(axis=-1)`` return (the same float32 operations in the same order:
``(c0 + c1 + c2) / 3`` is how NumPy's mean sums three values), bit for bit;
``tests/depth/test_channels.py`` checks it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["channel_max", "channel_mean"]


def channel_max(image: np.ndarray) -> np.ndarray:
    """``image.max(axis=-1)`` of an (..., C) array (C >= 1), computed plane by plane."""
    image = np.asarray(image)
    out = np.array(image[..., 0], copy=True)
    for c in range(1, image.shape[-1]):
        np.maximum(out, image[..., c], out=out)
    return out


def channel_mean(image: np.ndarray) -> np.ndarray:
    """``image.mean(axis=-1)`` of a float (..., C) array, computed plane by plane (float32 stays float32)."""
    image = np.asarray(image)
    if image.dtype not in (np.float32, np.float64) or image.shape[-1] > 4:
        return image.mean(axis=-1)  # NumPy sums these pairwise or in a wider type: not the same bits
    out = np.array(image[..., 0], copy=True)
    for c in range(1, image.shape[-1]):
        out += image[..., c]
    out /= image.dtype.type(image.shape[-1])
    return out
