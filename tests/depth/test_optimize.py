import numpy as np
import pytest

from depth.estimation.optimize import (confident_labels, eq12_energy, filter_cost_volume, graph_cut,
                                      local_minimum_labels, subpixel_refine, weighted_median_filter, winner_takes_all)


def _noisy_volume(rng, shape=(24, 24), n=12):
    truth = np.where(np.arange(shape[1])[None, :] < shape[1] // 2, 3, 8) * np.ones(shape, int)
    labels = np.arange(n)[:, None, None]
    volume = 0.01 * np.abs(labels - truth[None]).astype(np.float32)
    volume += 0.03 * rng.random((n,) + shape).astype(np.float32)
    return volume, truth


def test_eq12_energy_by_hand():
    volume = np.zeros((3, 2, 2), np.float32)
    volume[1] = 1.0
    labels = np.array([[0, 1], [2, 0]])
    anchor = np.array([[0, 0], [0, 0]])
    mask = np.array([[True, True], [False, True]])
    # data: 1 (the pixel at label 1); fidelity: |1-0| on ζ (the label-2 pixel is not in ζ);
    # smoothness: |0-1| + |2-0| horizontally, |0-2| + |1-0| vertically = 6.
    assert eq12_energy(labels, volume, anchor, mask, 0.5, 0.25) == pytest.approx(1 + 0.5 + 0.25 * 6)
    assert eq12_energy(labels, volume, anchor, mask, 0.5, 0.25, truncation=1) == pytest.approx(1 + 0.5 + 0.25 * 4)


def test_graph_cut_lowers_eq12_energy_against_wta(rng):
    volume, truth = _noisy_volume(rng)
    anchor, mask, conf = confident_labels(volume, 0.5)
    assert mask.mean() == pytest.approx(0.5, abs=0.05) and conf.min() >= 0
    lam1, lam2 = 0.002, 0.01
    cut = graph_cut(volume, anchor, mask, lam1, lam2)
    e_wta = eq12_energy(anchor, volume, anchor, mask, lam1, lam2)
    e_cut = eq12_energy(cut, volume, anchor, mask, lam1, lam2)
    assert e_cut < e_wta
    assert np.mean(cut == truth) > np.mean(anchor == truth)


def test_subpixel_parabola_finds_the_vertex():
    n = 9
    labels = np.arange(n, dtype=np.float64)[:, None, None]
    vertex = np.array([[3.3, 5.8], [1.0, 6.45]])
    volume = ((labels - vertex[None]) ** 2).astype(np.float32)
    refined = subpixel_refine(volume, winner_takes_all(volume))
    np.testing.assert_allclose(refined, vertex, atol=1e-4)


def test_cost_slice_filter_is_edge_aware(rng):
    volume, truth = _noisy_volume(rng)
    guide = np.where(truth == 3, 0.2, 0.8).astype(np.float32)
    filtered = filter_cost_volume(volume.copy(), guide, radius=3, eps=1e-4)
    assert np.mean(winner_takes_all(filtered) == truth) > np.mean(winner_takes_all(volume) == truth)
    assert np.mean(winner_takes_all(filtered) == truth) > 0.97


def test_weighted_median_removes_outliers_and_keeps_edges(rng):
    truth = np.where(np.arange(20)[None, :] < 10, 2, 7) * np.ones((20, 20), np.int32)
    noisy = truth.copy()
    noisy[5, 4] = 11
    noisy[12, 15] = 0
    guide = np.where(truth == 2, 0.1, 0.9).astype(np.float32)
    out = weighted_median_filter(noisy, 12, guide, radius=2, eps=1e-3)
    np.testing.assert_array_equal(out, truth)


def test_bad_parameters():
    volume = np.zeros((4, 8, 8), np.float32)
    with pytest.raises(ValueError, match="quantile"):
        confident_labels(volume, 1.0)
    with pytest.raises(ValueError, match="lambda"):
        graph_cut(volume, np.zeros((8, 8), int), np.ones((8, 8), bool), -1.0, 0.1)


@pytest.mark.parametrize("lam, energy_bound, label_bound", [(0.0005, 1e-3, 0.01), (0.003, 5e-3, 0.03)])
def test_one_expansion_cycle_is_within_a_stated_bound_of_convergence(lam, energy_bound, label_bound):
    """The pipeline runs one α-expansion cycle (DepthConfig.gc_cycles = 1): on a smooth
    multi-label scene its Eq. 12 energy is within 0.1 % (the default λ) / 0.5 % (6x the
    default) of the cycles run to convergence, with at most 1 % / 3 % of the labels
    different (measured: 0.02 % / 0.2 % and 0.3 % / 1.5 %; on the Lytro-sized benchmark
    volumes the second cycle changed no label)."""
    rng = np.random.default_rng(3)
    h = w = 48
    n = 16
    yy, xx = np.mgrid[0:h, 0:w]
    truth = np.clip(np.round(6 + 5 * np.sin(xx / 7.0) + 3 * np.cos(yy / 9.0)), 0, n - 1).astype(int)
    volume = (0.004 * np.abs(np.arange(n)[:, None, None] - truth[None])
              + 0.03 * rng.random((n, h, w))).astype(np.float32)
    anchor, mask, _ = confident_labels(volume, 0.5)
    one = graph_cut(volume, anchor, mask, lam, lam, None, 1)
    full = graph_cut(volume, anchor, mask, lam, lam, None, None)
    e_one, e_full = (eq12_energy(lab, volume, anchor, mask, lam, lam) for lab in (one, full))
    assert e_full <= e_one <= e_full * (1 + energy_bound)
    assert e_one < eq12_energy(anchor, volume, anchor, mask, lam, lam)
    assert np.mean(one != full) <= label_bound


def test_local_search_moves_labels_to_the_nearby_minimum_only():
    # one pixel per column: true minima at labels 2, 5 and 9; all start at label 4
    n = 12
    minima = np.array([2, 5, 9])
    volume = ((np.arange(n)[:, None, None] - minima[None, None, :]) ** 2).astype(np.float32) + 0.1
    start = np.full((1, 3), 4)
    assert local_minimum_labels(volume, start, 0).tolist() == [[4, 4, 4]]
    assert local_minimum_labels(volume, start, 1).tolist() == [[3, 5, 5]]  # bounded: never further than 1
    assert local_minimum_labels(volume, start, 2).tolist() == [[2, 5, 6]]
    refined = subpixel_refine(volume, start, search_labels=2)
    assert np.allclose(refined, [[2, 5, 6.5]])  # the parabola after the move (clipped to half a label short of 9)
    with pytest.raises(ValueError, match="search_labels"):
        local_minimum_labels(volume, start, -1)
