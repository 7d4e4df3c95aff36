"""The locally adaptive Wiener filter of the touchable surface: its transform and what it removes."""

from __future__ import annotations

import numpy as np
from scipy import fft

from palpation.local_wiener import dct_basis, denoise_local


def test_the_matrix_dct_is_scipys_orthonormal_dct():
    x = np.random.default_rng(0).normal(size=(3, 2, 10, 10))
    d = dct_basis(10)
    assert np.allclose(d @ x @ d.T, fft.dctn(x, axes=(2, 3), norm="ortho"), atol=1e-12)
    assert np.allclose(d.T @ (d @ x @ d.T) @ d, x, atol=1e-12)


def test_it_removes_correlated_noise_and_keeps_a_furrow():
    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:96, 0:96]
    furrow = -40e-6 * np.exp(-((x - 48) / 3.0) ** 2)            # a 40 µm furrow, 3 cells wide
    from scipy.ndimage import gaussian_filter

    noise = gaussian_filter(rng.normal(size=furrow.shape), 1.5)
    noise *= 10e-6 / noise.std()                                 # 10 µm rms, correlated over 1.5 cells
    out = denoise_local(furrow + noise, 10e-6, 1.5, 24)
    assert np.sqrt(np.mean((out - furrow) ** 2)) < 0.5 * 10e-6    # at least half the error gone
    assert out[:, 48].mean() < 0.8 * furrow[:, 48].mean()         # the furrow keeps 80 % of its depth
    assert np.array_equal(denoise_local(furrow, 0.0, 1.5, 24), furrow)   # no noise claimed: untouched


def _furrow_and_noise(size: int = 80, seed: int = 2):
    from scipy.ndimage import gaussian_filter

    y, x = np.mgrid[0:size, 0:size]
    furrow = -40e-6 * np.exp(-((x - size // 2) / 3.0) ** 2)
    noise = gaussian_filter(np.random.default_rng(seed).normal(size=furrow.shape), 1.5)
    return furrow, furrow + noise * (10e-6 / noise.std())


def test_large_patches_take_the_fft_path_and_give_the_same_result(monkeypatch):
    """Patches over ``_MATMUL_MAX_CELLS`` go through pocketfft (OpenBLAS multithreads those small
    products at a 20x CPU cost); the result is the matrix products' to rounding."""
    from palpation import local_wiener

    _, noisy = _furrow_and_noise()
    by_fft = denoise_local(noisy, 10e-6, 1.5, 72)
    monkeypatch.setattr(local_wiener, "_MATMUL_MAX_CELLS", 128)
    by_matmul = denoise_local(noisy, 10e-6, 1.5, 72)
    assert np.allclose(by_fft, by_matmul, rtol=0, atol=1e-15)
    assert not np.allclose(by_fft, noisy, atol=1e-6)  # it did filter


def test_the_oracle_pilot_bounds_the_filter_and_is_checked():
    """With the clean map as pilot (the oracle second stage of force_bound.md) the error is lower
    than the filter's own; a pilot of another shape is refused with a one-line error."""
    import pytest

    clean, noisy = _furrow_and_noise()
    own = np.sqrt(np.mean((denoise_local(noisy, 10e-6, 1.5, 24) - clean) ** 2))
    oracle = np.sqrt(np.mean((denoise_local(noisy, 10e-6, 1.5, 24, pilot=clean) - clean) ** 2))
    assert oracle < 0.8 * own
    with pytest.raises(ValueError, match="pilot"):
        denoise_local(noisy, 10e-6, 1.5, 24, pilot=clean[:-1])


def test_the_patch_is_set_on_the_skin_not_in_cells():
    """The patch side is PATCH_MM of skin at every grid the bench covers (30-100 µm): the former
    64-cell clamp cut it to 1.9 mm at 30 µm."""
    from palpation.local_wiener import PATCH_MM, patch_cells

    for spacing_m in (30e-6, 40e-6, 80e-6, 100e-6):
        assert abs(patch_cells(spacing_m) * spacing_m * 1e3 - PATCH_MM) <= 2 * spacing_m * 1e3


def test_the_progress_bar_is_told_every_step_it_is_advanced_by():
    """A live session's surface shows a progress bar (minutes on a large fine map): the steps announced
    up front are exactly the steps done, with and without z_std_m, and the result is unchanged."""
    from palpation.surface import SurfaceParams, touchable_heights

    class Bar:
        def __init__(self):
            self.total, self.done = 0, 0

        def update(self, n=1):
            self.done += n
            assert self.done <= self.total  # announced before they are done

    furrow, noisy = _furrow_and_noise(64)
    std = np.full(noisy.shape, 10e-6, np.float32)
    std[:, :30] = 2e-6  # two levels of the uncertainty ladder and their neighbours
    for z_std_m in (None, std):
        bar = Bar()
        out = touchable_heights(noisy, (80e-6, 80e-6), SurfaceParams(), z_std_m, progress=bar)
        assert bar.done == bar.total > 0
        assert np.array_equal(out, touchable_heights(noisy, (80e-6, 80e-6), SurfaceParams(), z_std_m))
