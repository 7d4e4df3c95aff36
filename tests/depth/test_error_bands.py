"""Where an illumination method's error is: band split and band oracle (depth.illumination.error_bands)."""

import numpy as np
import pytest
from scipy import ndimage

from depth.illumination.error_bands import band_labels, band_oracle_gains, split_bands


def _texture(rng, n=2, size=48):
    return np.clip(0.5 + 0.15 * ndimage.gaussian_filter(rng.standard_normal((n, size, size, 3)), (0, 1, 1, 0)), 0, 1)


def test_bands_sum_to_the_image_and_are_labelled(rng):
    x = _texture(rng)
    bands = split_bands(x)
    assert len(bands) == len(band_labels()) == 5
    assert np.allclose(sum(bands), x)
    with pytest.raises(ValueError, match="shape"):
        split_bands(x[0])


def test_the_oracle_finds_a_shading_error_in_the_coarse_band_and_noise_in_the_fine_one(rng):
    ref = _texture(rng)
    yy, xx = np.mgrid[0:48, 0:48] / 47.0
    shading = (0.6 + 0.8 * xx * yy)[None, :, :, None]  # a falloff: not removable by a gain and offset
    shaded = band_oracle_gains(ref * shading, ref)
    assert max(shaded, key=shaded.get) == ">8 px" and shaded[">8 px"] > 3.0
    noisy = band_oracle_gains(ref + 0.05 * rng.standard_normal(ref.shape), ref)
    assert max(noisy, key=noisy.get) == "<1 px" and noisy[">8 px"] < 0.5
