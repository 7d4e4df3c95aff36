import numpy as np
import pytest
from scipy import ndimage

from depth.estimation.shift import PhaseShifter, interp_shift, make_shifter, phase_shift


def _smooth(rng, shape=(40, 48, 3), sigma=2.0):
    return ndimage.gaussian_filter(rng.random(shape), (sigma, sigma, 0)[: len(shape)]).astype(np.float32)


def test_phase_shift_by_whole_pixels_is_exact_away_from_borders(rng):
    img = _smooth(rng)
    out = phase_shift(img, 2.0, -3.0)  # I(y + 2, x - 3)
    np.testing.assert_allclose(out[5:-5, 5:-5], img[7:-3, 2:-8], atol=1e-5)


def test_shift_direction_follows_eq5_for_both_methods(rng):
    img = np.zeros((32, 32), np.float32)
    img[16, 16] = 1.0
    img = ndimage.gaussian_filter(img, 1.5)
    for out in (phase_shift(img, 0.0, 1.5), interp_shift(img, 0.0, 1.5, "cubic")):
        cy, cx = ndimage.center_of_mass(np.clip(out, 0, None))
        assert cx == pytest.approx(16 - 1.5, abs=0.02) and cy == pytest.approx(16, abs=0.02)


@pytest.mark.parametrize("order, tol", [("cubic", 0.02), ("linear", 0.04)])
def test_interpolating_shift_agrees_with_phase_shift(rng, order, tol):
    img = _smooth(rng)
    a = phase_shift(img, 0.37, -1.61)
    b = interp_shift(img, 0.37, -1.61, order)
    scale = float(np.ptp(img))
    assert np.abs(a - b)[6:-6, 6:-6].max() < tol * scale


def test_shifter_reuses_spectrum_and_matches_function(rng):
    img = _smooth(rng, (24, 30))
    shifter = PhaseShifter(img, max_shift_px=3)
    for dy, dx in [(0.25, 0.5), (-1.2, 2.7)]:
        # Same result up to the padding (which differs with max_shift_px) seen near the borders.
        np.testing.assert_allclose(shifter.shift(dy, dx)[5:-5, 5:-5], phase_shift(img, dy, dx)[5:-5, 5:-5],
                                   atol=3e-3)
    planes = make_shifter(np.dstack([img, img]), "cubic").shift_planes(0.3, 0.1)
    assert planes.shape == (2, 24, 30)


def test_bad_arguments_are_refused(rng):
    with pytest.raises(ValueError, match="shape"):
        phase_shift(np.zeros((2, 3, 4, 5)), 0.1, 0.1)
    with pytest.raises(ValueError, match="order"):
        interp_shift(np.zeros((8, 8)), 0.1, 0.1, "quintic")
    with pytest.raises(ValueError, match="shift method"):
        make_shifter(np.zeros((8, 8)), "nearest")


def _band_limited(rng, n=96, cutoff=0.25, count=30):
    """A texture of ``count`` sinusoids below ``cutoff`` cycles/px and its exact shift."""
    comps = [(rng.uniform(-cutoff, cutoff), rng.uniform(-cutoff, cutoff), rng.uniform(0, 2 * np.pi),
              rng.uniform(0.2, 1.0)) for _ in range(count)]
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)

    def texture(dy, dx):
        return (0.5 + sum(a * np.cos(2 * np.pi * (fy * (y + dy) + fx * (x + dx)) + p) for fy, fx, p, a in comps)
                / count).astype(np.float32)
    return texture


def test_sinc_shift_matches_the_exact_band_limited_shift_as_well_as_the_phase_shift(rng):
    """On texture band-limited to a quarter of the sampling rate the 8-tap Lanczos shift is as
    close to the exact shift as the reflect-padded phase shift (both within 5e-3 of the range,
    the cubic kernel about 1e-2), and a whole-pixel shift is the plain sample."""
    from depth.estimation.shift import sinc_shift

    texture = _band_limited(rng)
    img = texture(0.0, 0.0)
    inner = slice(16, -16)
    for dy, dx in [(0.3, -0.7), (1.37, 2.11), (-2.4, 0.55)]:
        exact = texture(dy, dx)[inner, inner]
        err_sinc = np.abs(sinc_shift(img, dy, dx)[inner, inner] - exact).max()
        err_phase = np.abs(phase_shift(img, dy, dx)[inner, inner] - exact).max()
        err_cubic = np.abs(interp_shift(img, dy, dx, "cubic")[inner, inner] - exact).max()
        assert err_sinc < 5e-3 and err_sinc < 1.5 * err_phase and err_sinc < err_cubic
    np.testing.assert_array_equal(sinc_shift(img, 2.0, -1.0)[4:-4, 4:-4], img[6:-2, 3:-5])


def test_separable_cubic_is_opencv_warp_affine(rng):
    """The separable bicubic translation (one OpenCV sepFilter2D call for all channels) is
    cv2.warpAffine's to float32 rounding, borders included."""
    from depth.estimation.shift import SeparableShifter

    img = _smooth(rng)
    shifter = SeparableShifter(np.moveaxis(img, -1, 0), "cubic", max_shift_px=3.0)
    for dy, dx in [(0.37, -1.61), (-2.9, 0.05), (1.0, 2.0)]:
        got = np.moveaxis(shifter.shift(dy, dx), 0, -1)
        np.testing.assert_allclose(got, interp_shift(img, dy, dx, "cubic"), atol=1e-5)
    with pytest.raises(ValueError, match="separable shift method"):
        SeparableShifter(np.zeros((1, 8, 8)), "linear")
