"""The illumination methods behind depth.illumination.normalise: registration, fusion, view consistency."""

import numpy as np
import pytest
from scipy import ndimage

from depth.illumination.fusion import fuse, match_moments
from depth.lightfield.model import LightField
from depth.illumination.normalise import DEFAULT_METHOD, METHODS, normalise_lightfield, normalise_views
from depth.illumination.view_consistency import parallax_transfer, synthetic_view_row


def test_all_table_methods_are_registered_and_fusion_is_the_default():
    for name in ("fusion", "cgan", "reflectance", "tan-triggs", "clahe", "shen", "cidre"):
        assert name in METHODS
    assert DEFAULT_METHOD == "fusion"


@pytest.mark.parametrize("method", ["reflectance", "tan-triggs", "clahe", "shen", "cidre"])
def test_classic_methods_run_through_the_seam(method, rng):
    views = rng.uniform(0.1, 0.9, (3, 20, 24, 3)).astype(np.float32)
    out = normalise_views(views, method)
    assert out.shape == views.shape and out.dtype == np.float32
    assert 0.0 <= out.min() and out.max() <= 1.0


def test_fusion_blends_with_the_weight_and_matches_moments(rng):
    g = rng.uniform(0.3, 0.7, (2, 16, 16, 3)).astype(np.float32)
    r = (0.9 + 0.05 * rng.standard_normal((2, 16, 16, 3))).astype(np.float32)
    m = match_moments(r, g)
    assert np.allclose(m.mean(axis=(1, 2)), g.mean(axis=(1, 2)), atol=1e-5)
    assert np.allclose(m.std(axis=(1, 2)), g.std(axis=(1, 2)), atol=1e-5)
    assert np.allclose(fuse(g, r, 1.0), g)
    assert np.allclose(fuse(g, r, 0.0), np.clip(m, 0, 1), atol=1e-6)
    with pytest.raises(ValueError, match="weight"):
        fuse(g, r, 1.5)
    # Per band: the smooth band from one weight, the detail band (sigma 2 px) from the other.
    from scipy import ndimage

    low = lambda a: ndimage.gaussian_filter(np.asarray(a, np.float64), (0, 2, 2, 0))  # noqa: E731
    banded = fuse(g, r, 1.0, detail_weight=0.0)  # g's smooth band, the matched reflectance's detail
    assert np.allclose(banded, np.clip(low(g) + m - low(m), 0, 1), atol=1e-5)
    assert np.allclose(fuse(g, r, 0.7, detail_weight=0.7), fuse(g, r, 0.7))
    with pytest.raises(ValueError, match="detail_weight"):
        fuse(g, r, 0.5, detail_weight=-0.1)


def test_fusion_with_the_bundled_weights_on_a_light_field(rng):
    views = rng.uniform(0.2, 0.8, (3, 3, 40, 44, 3)).astype(np.float32)
    lf = normalise_lightfield(LightField(views=views))  # the default: fusion, bundled generator
    assert lf.views.shape == views.shape and lf.metadata["normalisation"] == "fusion"


def test_bad_views_get_clear_errors(rng):
    with pytest.raises(ValueError, match="shape"):
        normalise_views(rng.uniform(0, 1, (1, 8, 8, 2)), "clahe")
    bad = rng.uniform(0, 1, (1, 8, 8, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        normalise_views(bad, "fusion")
    with pytest.raises(ValueError, match="unknown normalisation"):
        normalise_views(rng.uniform(0, 1, (1, 8, 8, 3)), "magic")


def test_parallax_transfer_sees_copied_views_and_passes_the_input(monkeypatch):
    """Issue 11: the old metric rewarded copying the centre view's output to every view; this one
    measures how much of the known disparity between neighbouring views survives.  The rows come
    from a quiet camera (a quarter of the drawn sensor noise): with the full noise of these two dim
    rows the finest band's estimate is noise-limited, which is a property of the data, not of the
    metric under test."""
    from dataclasses import replace

    import depth.illumination.view_consistency as vc

    drawn = vc.sample_lighting
    monkeypatch.setattr(vc, "sample_lighting", lambda seed, variant="train": replace(
        drawn(seed, variant), noise_gain=drawn(seed, variant).noise_gain / 16, read_noise=drawn(seed, variant).read_noise / 4))
    rows = [synthetic_view_row(2_099_000 + k, n_views=5, shape=(96, 96)) for k in range(2)]
    inp = parallax_transfer(lambda v: v, rows)
    assert all(abs(inp[b] - 1) < 0.2 for b in ("0.1-0.2", "0.2-0.3", "0.3-0.45")), inp
    copied = parallax_transfer(lambda v: np.repeat(v[len(v) // 2:len(v) // 2 + 1], len(v), axis=0), rows)
    assert all(abs(v) < 1e-6 for v in copied.values()), copied
    half = parallax_transfer(lambda v: np.stack([fourier_half(x, k, len(v)) for k, x in enumerate(v)]), rows)
    assert 0.3 < half["mean 0.2-0.45"] < 0.7, half  # half the parallax undone: about 0.5 survives


def fourier_half(view, k, n, disparity_px=0.45):
    """Shift view k back by half its parallax (a method that keeps half the disparity)."""
    from depth.illumination.shift_transfer import fourier_shift

    return np.clip(fourier_shift(view, 0.5 * disparity_px * (k - (n - 1) / 2)), 0, 1)


def test_light_fields_decompose_every_view_by_default_and_can_share_the_centre_one():
    from depth.illumination.decomposition import reflectance_views

    views, _ = synthetic_view_row(2_099_001, n_views=3, shape=(48, 48))
    shared = reflectance_views(views, shared_illumination=True)
    separate = reflectance_views(views)
    assert np.array_equal(shared[1], separate[1])  # the centre view is decomposed itself
    assert np.abs(shared - separate).mean() * 255 < 10  # its illumination serves the others
    lf = LightField(views=views.reshape(1, 3, 48, 48, 3))
    out = normalise_lightfield(lf, "reflectance")
    assert np.array_equal(out.views.reshape(separate.shape), separate)
    fast = normalise_lightfield(lf, "reflectance", shared_illumination=True)
    assert np.array_equal(fast.views.reshape(shared.shape), shared)
