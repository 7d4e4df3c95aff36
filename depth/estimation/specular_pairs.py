"""A centre-free matching cost: opposite views compared with each other, for light that clips.

Every other cost of the pipeline compares a view ``s`` with the centre view.  Under a flash near
the lens (issue 10) the centre view is saturated over 12-26 % of the skin, and the pipeline
shifts the views by cubic convolution there (Eq. 5's phase shift rings at clipped highlights),
whose blur depends on the fraction of the shift: the shifted view is blurred, the centre is not,
and the cost prefers some labels for that alone.  This cost leaves the centre out.  For each
pair of opposite views ``s`` and ``-s`` and each label ``d``::

    a = grey of view  s sampled at p - d s       (where the centre point p appears in view s)
    b = grey of view -s sampled at p + d s
    C_pair(p, d) = mean over pairs of (1 - ZNCC_W(a, b)) / 2                     in [0, 1]

The two samples are shifted by opposite amounts, so with a symmetric kernel (cubic convolution)
both are blurred alike at every label, and ZNCC divides each window's contrast out; the pair's
baseline is twice a view's.  Where the centre clips, the sheen has moved in the other views,
which still see texture.  :func:`blend_pairs` mixes the volume into the pipeline's matched
volume with a share per pixel (``depth.pipeline.DepthConfig.pair_weight`` /
``pair_saturated_weight``; measured in ``assets/docs/depth.md``, "The flash, round 5").
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from depth.estimation.channels import channel_max, channel_mean
from depth.estimation.shift import PhaseShifter
from depth.estimation.zncc import CubicShifter, local_zncc
from depth.lightfield.strips import run_strips

__all__ = ["opposite_pairs", "pair_zncc_volume", "saturation_share_map", "blend_pairs"]


def opposite_pairs(offsets: Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
    """The offsets ``s`` (one of each pair, ``s > -s`` lexicographically) whose opposite ``-s`` is also given."""
    given = set(offsets)
    return sorted(o for o in given if o > (0, 0) and (-o[0], -o[1]) in given)


def pair_zncc_volume(views: np.ndarray, disparities: np.ndarray, offsets: Sequence[tuple[int, int]],
                     radius: int = 2, noise_sigma: float = 0.0, shift_method: str = "cubic",
                     threads: int = 1) -> np.ndarray:
    """C_pair (L, H, W) float32 in [0, 1] over the opposite pairs among ``offsets`` (module docstring).

    ``views`` (U, V, H, W, 3) in [0, 1]; ``disparities`` (L,) px; ``radius`` the ZNCC window's
    half-width (px); ``noise_sigma`` the views' noise (intensity units, added to both windows'
    variances as in :mod:`depth.estimation.zncc`); ``shift_method`` ``"cubic"`` or ``"phase"``.
    Labels are computed on ``threads`` threads (each slice alike whatever the count).
    """
    if shift_method not in ("phase", "cubic"):
        raise ValueError(f"pair cost shift must be 'phase' or 'cubic', got {shift_method!r}")
    views = np.asarray(views, np.float32)
    if views.ndim != 5:
        raise ValueError(f"pair_zncc_volume needs views of shape (U, V, H, W, C), got {views.shape}")
    pairs = opposite_pairs(offsets)
    if not pairs:
        raise ValueError("pair_zncc_volume needs at least one pair of opposite views among the offsets")
    u_n, v_n, h, w = views.shape[:4]
    uc, vc = u_n // 2, v_n // 2
    disparities = np.asarray(disparities, np.float64)
    max_shift = float(np.abs(disparities).max()) * max(uc, vc, 1) + 2.0
    make = PhaseShifter if shift_method == "phase" else CubicShifter
    shifters = [(du, dv, make(np.ascontiguousarray(channel_mean(views[uc + du, vc + dv])), max_shift),
                 make(np.ascontiguousarray(channel_mean(views[uc - du, vc - dv])), max_shift)) for du, dv in pairs]
    out = np.zeros((disparities.size, h, w), np.float32)

    def label(k: int) -> None:  # one label's slice (threads write disjoint slices)
        d = float(disparities[k])
        for du, dv, near, far in shifters:
            out[k] += local_zncc(near.shift(-d * du, -d * dv), far.shift(d * du, d * dv), radius, noise_sigma)

    run_strips(label, range(disparities.size), threads)
    out *= np.float32(-0.5 / len(shifters))
    out += np.float32(0.5)
    return out


def saturation_share_map(centre_view: np.ndarray, level: float, radius_px: float = 2.0) -> np.ndarray:
    """Share (H, W) float32 in [0, 1] of the centre view's pixels within a Gaussian of ``radius_px``
    that reach ``level`` in some channel (the clipped pixels and their neighbours, whose windows see them)."""
    import cv2

    clipped = (channel_max(np.asarray(centre_view, np.float32)) >= level).astype(np.float32)
    if radius_px <= 0:
        return clipped
    return np.clip(cv2.GaussianBlur(clipped, (0, 0), radius_px, borderType=cv2.BORDER_REFLECT) * 2.0, 0.0, 1.0)


def blend_pairs(volume: np.ndarray, pairs: np.ndarray, share: np.ndarray | float) -> np.ndarray:
    """``(1 - w) V + w (median V / median C_pair) C_pair`` (L, H, W) float32 with ``w`` = ``share``
    (a number or an (H, W) map in [0, 1]); the ratio of medians puts the two in the same units."""
    if volume.shape != pairs.shape:
        raise ValueError(f"matched volume {volume.shape} and pair volume {pairs.shape} differ in shape")
    share = np.asarray(share, np.float32)
    if share.ndim not in (0, 2) or (share.ndim == 2 and share.shape != volume.shape[1:]):
        raise ValueError(f"pair share must be a number or an (H, W) map of shape {volume.shape[1:]}, got {share.shape}")
    if float(share.min()) < 0.0 or float(share.max()) > 1.0:
        raise ValueError("pair share must lie in [0, 1]")
    scale = np.float32(float(np.median(volume)) / max(float(np.median(pairs)), 1e-9))
    return (volume + share * (scale * pairs - volume)).astype(np.float32, copy=False)  # float32 already
