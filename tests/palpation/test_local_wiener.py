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
