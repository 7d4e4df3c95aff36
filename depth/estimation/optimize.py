"""From a cost volume to a disparity map: cost-slice filtering, graph cuts on Eq. 12, sub-labels.

Stages (Sec. 3.4.1 of Ko et al. 2018, after Jeon et al. 2015):

1. :func:`filter_cost_volume` - each label slice ``C(·, d)`` is smoothed by the guided filter
   with the reference (centre) view as guide (fast cost-volume filtering, Hosni et al.).
2. :func:`confident_labels` - the winner-takes-all labels ``d_a`` and the inlier set ``ζ``:
   pixels whose cost curve has a distinct minimum.  The paper only says that ζ "contains the
   inlier pixels determined by building the cost volume and filtering each cost slice"; we use
   the peak-ratio confidence ``1 - c_min / c_second``, with ``c_second`` the lowest cost at
   least two labels away from the winner, and keep the pixels whose confidence reaches the
   ``quantile``-th quantile of the image's confidences (default: the better half).
3. :func:`graph_cut` - minimise Eq. 12,
   ``E(d) = Σ_l C(l, d_l) + λ1 Σ_{l∈ζ} |d_l - d_a(l)| + λ2 Σ_{(l,l')∈N} min(|d_l - d_l'|, T)``
   (labels in label units, 4-neighbourhood, ``T`` = ``truncation`` or ∞ for the paper's plain
   norm), by α-expansion (PyMaxflow ``fastmin.aexpansion_grid``; both the L1 and the truncated
   L1 distances are metrics, so expansion moves are valid).  :func:`eq12_energy` evaluates E
   so that tests can check that the cut lowers it.
4. :func:`subpixel_refine` - a parabola through the costs at ``d-1, d, d+1`` moves each label by
   ``(c₋ - c₊) / (2 (c₋ - 2c₀ + c₊))`` (clipped to ±0.5 label); optionally on another volume than
   the cut's, after moving each label to that volume's lowest cost within a few labels
   (:func:`local_minimum_labels`; the pipeline's detail refinement, ``assets/docs/depth.md``).
5. :func:`weighted_median_filter` - the Jeon et al. baseline's post-filter: a joint weighted
   median whose weights are guided-filter weights of the reference view (the histogram form of
   Ma et al. 2013: the guided-filtered cumulative label indicators cross one half at the median).
"""

from __future__ import annotations

import numpy as np

from depth.estimation.guided import GuidedFilter
from depth.lightfield.strips import run_strips

__all__ = ["filter_cost_volume", "winner_takes_all", "confident_labels", "eq12_energy",
           "graph_cut", "local_minimum_labels", "subpixel_refine", "weighted_median_filter"]


def filter_cost_volume(volume: np.ndarray, guide: "np.ndarray | GuidedFilter", radius: int = 5,
                       eps: float = 1e-4, threads: int | None = None) -> np.ndarray:
    """Guided-filter every slice of ``volume`` (L, H, W) with ``guide`` (H, W[, 3]); in place.

    Returns the same array (float32).  ``radius`` in pixels, ``eps`` in squared guide units;
    ``guide`` may be a :class:`GuidedFilter` already built (then ``radius`` and ``eps`` are its
    own), so that several volumes share one guide's statistics; ``threads``: slices filtered on
    that many threads (default all cores; OpenCV and NumPy release the GIL, the slices are
    independent, so the result does not depend on it).
    """
    gf = guide if isinstance(guide, GuidedFilter) else GuidedFilter(guide, radius, eps)

    def one(k: int) -> None:
        volume[k] = gf(volume[k])

    run_strips(one, range(volume.shape[0]), threads)
    return volume


def winner_takes_all(volume: np.ndarray) -> np.ndarray:
    """Label of the lowest cost per pixel, (H, W) int32."""
    return np.argmin(volume, axis=0).astype(np.int32)


def confident_labels(volume: np.ndarray, quantile: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """WTA labels ``d_a``, the inlier mask ``ζ`` and the peak-ratio confidence (all (H, W)).

    ``quantile`` in [0, 1): pixels with confidence at or above this quantile are inliers.
    """
    if not 0.0 <= quantile < 1.0:
        raise ValueError(f"confidence quantile must lie in [0, 1), got {quantile}")
    labels = winner_takes_all(volume)
    n = volume.shape[0]
    c_min = np.take_along_axis(volume, labels[None], axis=0)[0]
    idx = np.arange(n)[:, None, None]
    far = np.abs(idx - labels[None]) >= 2
    c_second = np.where(far, volume, np.inf).min(axis=0)
    c_second = np.where(np.isfinite(c_second), c_second, c_min)
    confidence = 1.0 - c_min / np.maximum(c_second, 1e-12)
    confidence = np.where(c_second > 1e-12, confidence, 0.0)  # a flat (all-zero) curve says nothing
    confidence = np.clip(confidence, 0.0, 1.0).astype(np.float32)
    threshold = np.quantile(confidence, quantile)
    return labels, confidence >= threshold, confidence


def _pairwise(n_labels: int, lambda2: float, truncation: float | None) -> np.ndarray:
    diff = np.abs(np.arange(n_labels)[:, None] - np.arange(n_labels)[None, :]).astype(np.float64)
    if truncation is not None:
        diff = np.minimum(diff, truncation)
    return lambda2 * diff


def _unary(volume: np.ndarray, anchor: np.ndarray, mask: np.ndarray, lambda1: float) -> np.ndarray:
    """(H, W, L) float64: C(l, d) + λ1 |d - d_a(l)| on ζ (the data term and the data fidelity)."""
    n = volume.shape[0]
    unary = np.ascontiguousarray(np.moveaxis(volume, 0, -1), dtype=np.float64)  # C order for PyMaxflow
    fidelity = np.abs(np.arange(n)[None, None, :] - anchor[..., None]) * lambda1
    np.add(unary, fidelity, out=unary, where=mask[..., None])
    return unary


def eq12_energy(labels: np.ndarray, volume: np.ndarray, anchor: np.ndarray, mask: np.ndarray,
                lambda1: float, lambda2: float, truncation: float | None = None) -> float:
    """Eq. 12's energy of a labelling (H, W) int: data + λ1 fidelity on ζ + λ2 smoothness."""
    labels = np.asarray(labels, dtype=np.int64)
    data = float(np.take_along_axis(volume, labels[None], axis=0).sum(dtype=np.float64))
    fidelity = float(lambda1 * np.abs(labels - anchor)[mask].sum())
    dh = np.abs(np.diff(labels, axis=1)).astype(np.float64)
    dv = np.abs(np.diff(labels, axis=0)).astype(np.float64)
    if truncation is not None:
        dh, dv = np.minimum(dh, truncation), np.minimum(dv, truncation)
    return data + fidelity + float(lambda2 * (dh.sum() + dv.sum()))


def graph_cut(volume: np.ndarray, anchor: np.ndarray, mask: np.ndarray, lambda1: float = 0.002,
              lambda2: float = 0.002, truncation: float | None = None, max_cycles: int | None = 3,
              initial: np.ndarray | None = None) -> np.ndarray:
    """Minimise Eq. 12 by α-expansion (PyMaxflow); returns labels (H, W) int32.

    ``volume`` (L, H, W) costs; ``anchor`` (H, W) the WTA labels d_a; ``mask`` (H, W) bool ζ;
    ``lambda1``, ``lambda2`` in cost units per label of difference; ``truncation`` in labels
    (None: the plain L1 of the paper); ``max_cycles`` expansion sweeps over all labels (None:
    until a sweep changes no label; the pipeline runs one, see ``DepthConfig.gc_cycles``).
    """
    import maxflow.fastmin  # noqa: PLC0415 - compiled extension, imported when used

    if lambda1 < 0 or lambda2 < 0:
        raise ValueError(f"lambda1 and lambda2 must be >= 0, got {lambda1}, {lambda2}")
    unary = _unary(volume, anchor, mask, lambda1)
    pairwise = _pairwise(volume.shape[0], lambda2, truncation)
    labels = (np.argmin(unary, axis=-1) if initial is None else np.asarray(initial)).astype(np.int32)
    labels = np.ascontiguousarray(labels)
    maxflow.fastmin.aexpansion_grid(unary, pairwise, max_cycles=max_cycles, labels=labels)
    return labels.astype(np.int32)


def local_minimum_labels(volume: np.ndarray, labels: np.ndarray, search_labels: int) -> np.ndarray:
    """The label of lowest cost within ``labels ± search_labels`` (H, W) int64, per pixel.

    ``volume`` (L, H, W) costs; ``labels`` (H, W) int the labels to start from (e.g. the graph
    cut's); ``search_labels`` >= 0 (0: ``labels`` as they are).  Ties keep the nearer label.
    """
    if int(search_labels) < 0:
        raise ValueError(f"search_labels must be >= 0, got {search_labels!r}")
    n = volume.shape[0]
    labels = np.asarray(labels, dtype=np.int64)
    best = labels.copy()
    best_cost = np.take_along_axis(volume, labels[None], 0)[0]
    for step in range(1, int(search_labels) + 1):
        for offset in (-step, step):
            candidate = np.clip(labels + offset, 0, n - 1)
            cost = np.take_along_axis(volume, candidate[None], 0)[0]
            better = cost < best_cost
            best[better] = candidate[better]
            best_cost = np.where(better, cost, best_cost)
    return best


def subpixel_refine(volume: np.ndarray, labels: np.ndarray, search_labels: int = 0) -> np.ndarray:
    """Fractional labels (H, W) float32: parabola fit on the costs around each label.

    ``search_labels`` > 0 first moves each label to the lowest cost of ``volume`` within
    ``± search_labels`` of it (:func:`local_minimum_labels`), so that a volume other than the
    one the labels were chosen on (the pipeline's detail volume, ``DepthConfig.subpixel_zncc_weight``)
    refines them; the move is bounded, so the labels' robustness is kept.
    """
    n = volume.shape[0]
    labels = np.asarray(labels, dtype=np.int64)
    if search_labels:
        labels = local_minimum_labels(volume, labels, search_labels)
    lo = np.clip(labels - 1, 0, n - 1)
    hi = np.clip(labels + 1, 0, n - 1)
    c0 = np.take_along_axis(volume, labels[None], 0)[0].astype(np.float64)
    cm = np.take_along_axis(volume, lo[None], 0)[0].astype(np.float64)
    cp = np.take_along_axis(volume, hi[None], 0)[0].astype(np.float64)
    curvature = cm - 2.0 * c0 + cp
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(curvature > 1e-12, (cm - cp) / (2.0 * curvature), 0.0)
    interior = (labels > 0) & (labels < n - 1)
    offset = np.where(interior, np.clip(offset, -0.5, 0.5), 0.0)
    return (labels + offset).astype(np.float32)


def weighted_median_filter(labels: np.ndarray, n_labels: int, guide: np.ndarray, radius: int = 7,
                           eps: float = 1e-3) -> np.ndarray:
    """Joint weighted median of integer ``labels`` (H, W) with guided-filter weights of ``guide``.

    For each level k the guided-filtered indicator ``[label <= k]`` is the weighted share of the
    window at or below k; the median is the first level whose share reaches 1/2.  ``radius``
    pixels, ``eps`` in squared guide units.  Returns (H, W) int32.
    """
    labels = np.asarray(labels, dtype=np.int32)
    gf = GuidedFilter(guide, radius, eps)
    out = np.full(labels.shape, n_labels - 1, dtype=np.int32)
    found = np.zeros(labels.shape, dtype=bool)
    for k in range(int(labels.min()), int(labels.max())):
        share = gf((labels <= k).astype(np.float32))
        hit = (share >= 0.5) & ~found
        out[hit] = k
        found |= hit
    out[~found] = labels.max()
    return out
