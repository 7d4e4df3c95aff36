"""The oracle bounds of palpation.bench_force_bound: their band ratio and the oracle Wiener filter."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from palpation.bench_force_bound import band_noise_to_signal, oracle_wiener
from palpation.denoise import NoiseSpectrum


def _skin_like(n: int = 96, seed: int = 4) -> np.ndarray:
    return ndimage.gaussian_filter(np.random.default_rng(seed).normal(size=(n, n)), 3.0) * 20e-6


def test_band_ratio_is_the_power_ratio_per_band():
    clean = _skin_like()
    ratios = band_noise_to_signal(clean, 0.5 * clean, 80e-6)
    assert np.allclose(ratios, 0.25)  # an error that is half the skin: a quarter of its power in every band
    white = np.random.default_rng(1).normal(size=clean.shape) * 5e-6
    fine = band_noise_to_signal(clean, white, 80e-6)
    assert fine[-2] > 10 * fine[0]  # white error outweighs smooth skin most in the top octave


def test_the_oracle_wiener_filter_beats_no_filter_and_keeps_a_clean_map():
    clean = _skin_like()
    noise = ndimage.gaussian_filter(np.random.default_rng(2).normal(size=clean.shape), 1.5)
    noise *= 10e-6 / noise.std()
    out = oracle_wiener(clean, clean + noise, NoiseSpectrum(10e-6, 1.5))
    assert np.sqrt(np.mean((out - clean) ** 2)) < 0.7 * 10e-6
    assert np.allclose(oracle_wiener(clean, clean, NoiseSpectrum(0.0, 0.0)), clean, atol=1e-12)
