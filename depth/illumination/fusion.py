"""Fusion of the CGAN output with the reflectance image (Sec. 3.2 of Ko et al. 2018).

``refined = w * CGAN(view) + (1 - w) * M(reflectance(view))`` for every sub-aperture view,
where ``reflectance`` is the weighted variational decomposition of :mod:`depth.illumination.decomposition`
(the paper's Fig. 5c) and ``M`` matches the reflectance image's mean and standard deviation,
per view and channel, to the CGAN output's.  The paper blends the two without saying how their
brightness is reconciled; the reflectance ``exp(r)`` is about 1 on lit skin, far brighter than
the references, so without ``M`` any ``w < 1`` would mostly shift the brightness.  With ``M``
the reflectance contributes texture and no brightness change.

The default weights :data:`DEFAULT_FUSION_WEIGHT` (and :data:`DEFAULT_DETAIL_WEIGHT` of the per-band
rule) were chosen on the validation seeds of the training renderer (never the test seeds, never the
held-out renderer) by ``palpate eval-illumination`` (:func:`depth.illumination.evaluate.tune_baselines`);
see ``assets/docs/reports/table1.md``.  For the shipped gain-field generator the validation optimum is
w = 1.0 in both bands: the reflectance adds nothing, and the fusion equals the CGAN.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from depth.illumination.cgan import SingleViewPass, cgan_views
from depth.illumination.decomposition import check_views, reflectance_views

__all__ = ["DEFAULT_FUSION_WEIGHT", "DEFAULT_DETAIL_WEIGHT", "SPLIT_SIGMA_PX", "match_moments", "fuse", "fusion_views"]

#: CGAN weight w of the fusion (validation-chosen; see module docstring).
DEFAULT_FUSION_WEIGHT = 1.0
#: CGAN weight in the detail band (None: the same as :data:`DEFAULT_FUSION_WEIGHT`; validation-chosen).
DEFAULT_DETAIL_WEIGHT: float | None = None
#: Gaussian sigma (px) splitting the smooth and the detail band of the per-band fusion.
SPLIT_SIGMA_PX = 2.0


def match_moments(image: np.ndarray, like: np.ndarray) -> np.ndarray:
    """Affinely map each view's channels of ``image`` (N, H, W, C) to the mean/std of ``like``."""
    axes = (1, 2)
    mu_i, sd_i = image.mean(axis=axes, keepdims=True), image.std(axis=axes, keepdims=True)
    mu_l, sd_l = like.mean(axis=axes, keepdims=True), like.std(axis=axes, keepdims=True)
    return (image - mu_i) * (sd_l / np.maximum(sd_i, 1e-6)) + mu_l


def fuse(cgan_out: np.ndarray, reflectance: np.ndarray, weight: float = DEFAULT_FUSION_WEIGHT,
         detail_weight: float | None = None) -> np.ndarray:
    """``w * cgan_out + (1 - w) * match_moments(reflectance, cgan_out)``, clipped to [0, 1].

    ``detail_weight`` (default: ``weight``): the CGAN's share in the detail band (the image minus
    its Gaussian blur of :data:`SPLIT_SIGMA_PX`), ``weight`` then being its share in the smooth
    band - a per-band fusion rule (both chosen on validation by ``palpate eval-illumination``).
    """
    for name, value in (("weight", weight), ("detail_weight", weight if detail_weight is None else detail_weight)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"fusion {name} must lie in [0, 1], got {value!r}")
    if cgan_out.shape != reflectance.shape:
        raise ValueError(f"fusion inputs differ in shape: {cgan_out.shape} vs {reflectance.shape}")
    other = match_moments(reflectance, cgan_out)
    fused = weight * cgan_out + (1.0 - weight) * other
    if detail_weight is not None and detail_weight != weight:
        from scipy import ndimage

        def detail(a: np.ndarray) -> np.ndarray:
            return a - ndimage.gaussian_filter(a, (0, SPLIT_SIGMA_PX, SPLIT_SIGMA_PX, 0), mode="reflect")

        fused = fused + (detail_weight - weight) * (detail(cgan_out) - detail(other))
    return np.clip(fused, 0.0, 1.0).astype(np.float32)


def fusion_views(views: np.ndarray, weight: float = DEFAULT_FUSION_WEIGHT,
                 weights: str | os.PathLike | None = None, batch_size: int = 8,
                 decomposition: dict[str, Any] | None = None, detail_weight: float | None = DEFAULT_DETAIL_WEIGHT,
                 centre_pass: SingleViewPass | None = None, **_: Any) -> np.ndarray:
    """The ``"fusion"`` method of :mod:`depth.illumination.normalise` (the project's default).

    ``weight`` is the CGAN's share w; ``weights`` a generator file (default: the bundled one);
    ``decomposition`` keyword options of :func:`depth.illumination.decomposition.intrinsic_decomposition`;
    ``centre_pass`` the generator's output of a single view, if known (:func:`depth.illumination.cgan.cgan_views`).
    """
    views = check_views(views)
    g = cgan_views(views, weights=weights, batch_size=batch_size, centre_pass=centre_pass)
    r = reflectance_views(views, **(decomposition or {}))
    return fuse(g, r, weight, detail_weight)
