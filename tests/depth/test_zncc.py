"""The ZNCC term (depth.estimation.zncc): invariant to a local gain and offset, minimal at the true shift."""

import numpy as np
import pytest
from scipy import ndimage

from depth.estimation.zncc import blend_zncc, local_zncc, zncc_cost_volume
from depth.synthetic.lightfield import warp_view


def _texture(seed=0, size=48):
    rng = np.random.default_rng(seed)
    tex = ndimage.gaussian_filter(rng.random((size, size, 3)), (1.2, 1.2, 0))
    return ((tex - tex.min()) / np.ptp(tex) * 0.6 + 0.2).astype(np.float32)


def test_local_zncc_ignores_a_smooth_gain_and_offset():
    a = _texture()[..., 0]
    yy, xx = np.mgrid[0:1:48j, 0:1:48j]
    gain = (0.5 + 0.4 * xx + 0.2 * yy).astype(np.float32)  # a vignetting-like field
    z = local_zncc(a, gain * a + 0.05, radius=2)
    assert np.median(z) > 0.98  # a smooth gain is nearly constant over a 5x5 window
    other = _texture(seed=1)[..., 0]
    assert np.median(local_zncc(a, other, radius=2)) < 0.5
    with pytest.raises(ValueError, match="radius"):
        local_zncc(a, a, radius=0)


def test_zncc_volume_finds_the_disparity_of_gained_views():
    tex, d, n = _texture(), 0.6, 3
    disp = np.full(tex.shape[:2], d, np.float32)
    views = np.stack([np.stack([warp_view(tex, disp, u - 1, v - 1) for v in range(n)]) for u in range(n)])
    views[0] *= 0.5  # one row of views half as bright: the ZNCC does not see it
    offsets = [(u - 1, v - 1) for u in range(n) for v in range(n) if (u, v) != (1, 1)]
    labels = np.linspace(-1.0, 1.0, 21)
    vol = zncc_cost_volume(views, labels, offsets, radius=2, noise_sigma=0.003)
    assert vol.shape == (21, 48, 48) and 0.0 <= vol.min() and vol.max() <= 1.0
    best = labels[np.argmin(vol[:, 8:-8, 8:-8], axis=0)]
    assert np.mean(np.abs(best - d) < 0.11) > 0.95
    np.testing.assert_array_equal(vol, zncc_cost_volume(views, labels, offsets, radius=2, noise_sigma=0.003,
                                                        threads=3))  # labels on threads: the same sums
    mixed = blend_zncc(np.full_like(vol, 0.02), vol, 0.5)
    assert mixed.dtype == np.float32 and np.argmin(mixed[:, 24, 24]) == np.argmin(vol[:, 24, 24])
    with pytest.raises(ValueError, match="weight"):
        blend_zncc(vol, vol, 1.5)


def test_cubic_shifter_matches_opencvs_bicubic_translation():
    from depth.estimation.shift import interp_shift
    from depth.estimation.zncc import CubicShifter

    img = _texture()[..., 1]
    shifter = CubicShifter(img, 3.0)
    for dy, dx in ((0.3, -1.7), (-2.25, 0.0), (1.0, 2.5)):
        ours, ref = shifter.shift(dy, dx), interp_shift(img, dy, dx, "cubic")
        assert np.abs(ours - ref)[4:-4, 4:-4].max() < 1e-4
    with pytest.raises(ValueError, match="padding"):
        shifter.shift(5.0, 0.0)


def test_pipeline_zncc_term_makes_unequal_views_match_without_flat_fielding():
    from depth.lightfield.model import LightField
    from depth.pipeline import DepthError, estimate, preset

    tex, d, n = _texture(size=64), 0.4, 5
    disp = np.full(tex.shape[:2], d, np.float32)
    views = np.stack([np.stack([warp_view(tex, disp, u - 2, v - 2) for v in range(n)]) for u in range(n)])
    yy, xx = np.mgrid[0:1:64j, 0:1:64j]
    for u in range(n):  # every view its own smooth gain field, the centre untouched
        for v in range(n):
            if (u, v) != (2, 2):
                views[u, v] *= (0.55 + 0.25 * ((u + v) % 3) / 2 + 0.2 * xx * (v - 2) / 2)[..., None].astype(np.float32)
    lf = LightField(views=np.clip(views, 0, 1).astype(np.float32), metadata={})
    common = dict(photometric="none", disp_min=-1.0, disp_max=1.0, n_labels=21, hole_filling=False, uncertainty=False,
                  zncc_min_size_px=0)  # 64² px views: below the default's size for the term
    inner = (slice(12, -12), slice(12, -12))
    with_zncc, _, diag = estimate(lf, preset("paper", zncc_weight=1.0, **common), track_memory=False)
    without, _, _ = estimate(lf, preset("paper", zncc_weight=0.0, **common), track_memory=False)
    err_with = np.sqrt(np.mean((with_zncc - d)[inner] ** 2))
    err_without = np.sqrt(np.mean((without - d)[inner] ** 2))
    assert err_with < 0.05 and err_with < 0.5 * err_without
    assert "zncc" in diag["stages"] and diag["n_views_zncc"] == 24  # a 5x5 light field: every view
    _, _, small = estimate(lf, preset("paper", **{**common, "zncc_min_size_px": 96}), track_memory=False)
    assert small["zncc"] is False and "zncc" not in small["stages"]
    with pytest.raises(DepthError, match="zncc_weight"):
        preset("paper", zncc_weight=1.5)


def test_a_flat_window_without_noise_is_no_match_not_nan():
    a = _texture()[..., 0]
    flat = np.full_like(a, 0.4)
    assert np.abs(local_zncc(a, flat, radius=2, noise_sigma=0.0)).max() < 0.01
    views = np.stack([np.stack([flat[..., None].repeat(3, -1)] * 3)] * 3)
    vol = zncc_cost_volume(views, np.linspace(-0.5, 0.5, 5), [(0, 1), (1, 0)], radius=2, noise_sigma=0.0)
    assert np.all(np.isfinite(vol)) and np.abs(vol - 0.5).max() < 0.01  # ZNCC ~0: neither match nor anti-match


def test_per_sample_weights_leave_out_a_corrupted_view_where_they_are_zero():
    tex, d, n = _texture(), 0.6, 3
    disp = np.full(tex.shape[:2], d, np.float32)
    views = np.stack([np.stack([warp_view(tex, disp, u - 1, v - 1) for v in range(n)]) for u in range(n)])
    offsets = [(u - 1, v - 1) for u in range(n) for v in range(n) if (u, v) != (1, 1)]
    labels = np.linspace(-1.0, 1.0, 21)
    clean = zncc_cost_volume(views, labels, offsets, radius=2, noise_sigma=0.003)
    ones = np.ones(views.shape[:4], np.float32)
    np.testing.assert_allclose(zncc_cost_volume(views, labels, offsets, 2, 0.003, sample_weights=ones), clean,
                               atol=1e-5)
    corrupted = views.copy()
    corrupted[0, 0] = _texture(seed=5)  # one view sees something else entirely (a moving sheen, say)
    spoiled = zncc_cost_volume(corrupted, labels, offsets, 2, 0.003)
    weights = ones.copy()
    weights[0, 0] = 0.0
    mended = zncc_cost_volume(corrupted, labels, offsets, 2, 0.003, sample_weights=weights)
    assert np.abs(spoiled - clean).max() > 0.02  # it moved the volume ...
    others = [o for o in offsets if o != (-1, -1)]
    np.testing.assert_allclose(mended, zncc_cost_volume(views, labels, others, 2, 0.003), atol=1e-5)  # ... not now


def test_sample_weights_of_the_wrong_shape_are_a_clear_error():
    views = np.random.default_rng(0).uniform(0.2, 0.8, (3, 3, 20, 20, 3)).astype(np.float32)
    offsets = [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0)]
    with pytest.raises(ValueError, match="sample_weights"):
        zncc_cost_volume(views, np.linspace(-0.5, 0.5, 5), offsets, sample_weights=np.ones((3, 3, 10, 10)))
