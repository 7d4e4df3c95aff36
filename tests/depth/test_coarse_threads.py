"""The coarse sweep runs blocks of labels on every core: the result does not depend on the split."""

import numpy as np

import depth.estimation.coarse as coarse


def test_coarse_sweep_is_the_same_bits_for_any_label_block(monkeypatch, rng):
    views = np.clip(rng.random((3, 3, 40, 44, 3), dtype=np.float32), 0, 1)
    views = np.stack([[np.roll(views[1, 1], (a - 1, b - 1), axis=(0, 1)) for b in range(3)] for a in range(3)])
    offsets = [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0)]
    weights = np.ones(views.shape[:4], np.float32)
    weights[0, 0, :10] = 0.25
    results = []
    for block in (1, 5, 1000):
        monkeypatch.setattr(coarse, "_LABEL_BLOCK", block)
        out = coarse.coarse_sweep(views, offsets, (-2.0, 2.0), scale=1, step_px=0.1, weights=weights)
        results.append(out)
    for other in results[1:]:
        assert np.array_equal(other.disparity, results[0].disparity)
        assert other.range_px == results[0].range_px
