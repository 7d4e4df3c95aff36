import numpy as np
import pytest
from scipy import ndimage

from depth.estimation.specular_pairs import blend_pairs, opposite_pairs, pair_zncc_volume, saturation_share_map
from depth.estimation.zncc import zncc_cost_volume
from depth.lightfield.model import LightField
from depth.pipeline import DepthConfig, DepthError, estimate
from tests.depth.test_pipeline import _plane


def _views(rng, d, n=3, size=32):
    return _plane(rng, d, n, size)


def test_opposite_pairs_keep_one_of_each_pair_whose_opposite_is_given():
    offsets = [(-1, -1), (-1, 0), (0, 1), (1, 1), (1, 0), (2, 0)]
    assert opposite_pairs(offsets) == [(1, 0), (1, 1)]
    assert opposite_pairs([(1, 0), (2, 0)]) == []


@pytest.mark.parametrize("shift", ["cubic", "phase"])
def test_pair_cost_finds_the_disparity_where_the_centre_view_is_saturated(rng, shift):
    """The centre-referenced ZNCC has nothing to match on a clipped centre; the pair cost does not need it."""
    d_true = 0.4
    views = _views(rng, d_true)
    views[1, 1] = 1.0  # the centre view saturated everywhere
    labels = np.linspace(-1.0, 1.0, 21)
    offsets = [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0)]
    pairs = pair_zncc_volume(views, labels, offsets, radius=2, noise_sigma=0.002, shift_method=shift)
    assert pairs.shape == (21, 32, 32) and pairs.dtype == np.float32
    assert 0.0 <= pairs.min() and pairs.max() <= 1.0
    inner = (slice(6, -6), slice(6, -6))
    best = labels[np.argmin(pairs, axis=0)][inner]
    assert np.mean(np.abs(best - d_true) < 0.06) > 0.95
    centred = zncc_cost_volume(views, labels, offsets, 2, 0.002, shift)
    assert np.mean(np.abs(labels[np.argmin(centred, axis=0)][inner] - d_true) < 0.06) < 0.5


def test_pair_cost_needs_a_pair(rng):
    with pytest.raises(ValueError, match="pair of opposite views"):
        pair_zncc_volume(_views(rng, 0.0), np.array([0.0, 0.1]), [(1, 0), (0, 1)])
    with pytest.raises(ValueError, match="shift"):
        pair_zncc_volume(_views(rng, 0.0), np.array([0.0]), [(1, 0), (-1, 0)], shift_method="linear")


def test_blend_pairs_mixes_per_pixel_in_the_volume_units():
    rng = np.random.default_rng(0)
    volume = rng.random((4, 5, 6)).astype(np.float32)
    pairs = (rng.random((4, 5, 6)) * 3).astype(np.float32)
    np.testing.assert_array_equal(blend_pairs(volume, pairs, 0.0), volume)
    scale = np.median(volume) / np.median(pairs)
    np.testing.assert_allclose(blend_pairs(volume, pairs, 1.0), scale * pairs, rtol=1e-5)
    share = np.zeros((5, 6), np.float32)
    share[2, 3] = 1.0
    out = blend_pairs(volume, pairs, share)
    np.testing.assert_allclose(out[:, 2, 3], scale * pairs[:, 2, 3], rtol=1e-5)
    np.testing.assert_array_equal(out[:, 0, 0], volume[:, 0, 0])
    with pytest.raises(ValueError, match="shape"):
        blend_pairs(volume, pairs, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        blend_pairs(volume, pairs, 1.5)


def test_saturation_share_map_marks_clipped_pixels_and_their_neighbours():
    centre = np.full((20, 20, 3), 0.5, np.float32)
    centre[10, 10] = 1.0
    near = saturation_share_map(centre, 0.985, radius_px=2.0)
    assert near[10, 10] > near[10, 12] > near[10, 16] and near[0, 0] == 0.0
    np.testing.assert_array_equal(saturation_share_map(centre, 0.985, 0.0) > 0, channel_clipped(centre))


def channel_clipped(view):
    return view.max(axis=-1) >= 0.985


def test_pipeline_pair_option_runs_only_where_the_views_clip(rng):
    lf = LightField(_views(rng, 0.3, n=5, size=40))
    base = estimate(lf, DepthConfig(), track_memory=False)
    on = estimate(lf, DepthConfig(pair_weight=0.3, pair_saturated_weight=0.6), track_memory=False)
    np.testing.assert_array_equal(base[0], on[0])  # nothing clips: the option does not run
    assert "pairs" not in on[2]["stages"]
    forced = estimate(lf, DepthConfig(pair_weight=0.3, pair_only_when_clipped=False), track_memory=False)
    assert "pairs" in forced[2]["stages"] and forced[2]["pairs"]["n_pairs"] == 4
    assert np.abs(forced[0] - 0.3)[8:-8, 8:-8].max() < 0.03


@pytest.mark.parametrize("field, value", [("pair_weight", 1.5), ("pair_saturated_weight", -0.1),
                                          ("pair_view_step", 0), ("subpixel_clipped_search_labels", -1)])
def test_pair_and_clipped_search_settings_are_checked_up_front(field, value):
    with pytest.raises(DepthError, match=f"DepthConfig.{field}"):
        DepthConfig(**{field: value})


def test_flash_diagnosis_helpers():
    from depth.bench import flash

    rng = np.random.default_rng(3)
    smooth = ndimage.gaussian_filter(rng.random((64, 64, 3)), (4, 4, 0)).astype(np.float32)
    sharp = rng.random((64, 64, 3)).astype(np.float32)
    assert flash._high_power_share(sharp) > 0.3 > 0.05 > flash._high_power_share(smooth)
    truth = rng.random((64, 64))
    mask = np.ones((34, 34), bool)
    assert flash._detail_corr(truth, truth, mask) == pytest.approx(1.0)
    assert abs(flash._detail_corr(rng.random((64, 64)), truth, mask)) < 0.2
    assert flash._mse(truth + 0.1, truth) == pytest.approx(0.01)
