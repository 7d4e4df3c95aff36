"""Photometric invariance, the coarse sweep, noise, bad views, hole filling modes, the WTA reference."""

import warnings

import numpy as np
import pytest
from scipy import ndimage

from depth.estimation.coarse import coarse_sweep
from depth.estimation.photometric import bad_views, flat_field, noise_sigma, saturation_weights
from depth.estimation.refine import hole_fill
from depth.lightfield.model import LightField
from depth.pipeline import DepthError, DepthWarning, estimate, preset
from depth.synthetic.lightfield import warp_view


def _plane(rng, d, n=5, size=64):
    tex = ndimage.gaussian_filter(rng.random((size, size, 3)), (1.2, 1.2, 0))
    tex = ((tex - tex.min()) / np.ptp(tex) * 0.6 + 0.2).astype(np.float32)
    c = n // 2
    disp = np.full((size, size), d, np.float32)
    return np.stack([np.stack([warp_view(tex, disp, u - c, v - c) for v in range(n)]) for u in range(n)])


def _vignette(views, corner=0.5, falloff=0.3):
    n, _, h, w, _ = views.shape
    c = n // 2
    yy, xx = np.mgrid[-1:1:h * 1j, -1:1:w * 1j]
    out = views.copy()
    for u in range(n):
        for v in range(n):
            du, dv = u - c, v - c
            rho2 = (du * du + dv * dv) / (2 * c * c)
            field = (1 - (1 - corner) * rho2) * (1 - falloff * ((yy - 0.4 * du / c) ** 2 + (xx - 0.4 * dv / c) ** 2) / 2)
            out[u, v] = views[u, v] * field[..., None]
    return out.astype(np.float32)


def _offsets(n):
    c = n // 2
    return [(u - c, v - c) for u in range(n) for v in range(n) if (u, v) != (c, c)]


def test_flat_field_undoes_moving_vignetting_and_leaves_equal_views_alone(rng):
    views = _plane(rng, 0.4)
    vign = _vignette(views)
    coarse = np.full(views.shape[2:4], 0.4, np.float32)
    fixed = flat_field(vign, coarse, _offsets(5), "poly").views
    inner = (slice(8, -8), slice(8, -8))
    assert np.abs(vign[0, 0][inner] / views[0, 0][inner] - 1).max() > 0.4
    # every view is brought to the centre view's photometry (which has its own falloff)
    expected = views[0, 0] * (vign[2, 2] / views[2, 2])
    assert np.median(np.abs(fixed[0, 0][inner] / expected[inner] - 1)) < 0.02
    same = flat_field(views, coarse, _offsets(5), "poly").views
    assert np.abs(same - views)[:, :, 8:-8, 8:-8].max() < 0.01  # equal views: (nearly) equal views


def test_second_pass_and_higher_degree_follow_a_steep_moving_cos4_falloff(rng):
    views = _plane(rng, 0.4)
    n, _, h, w, _ = views.shape
    yy, xx = np.mgrid[-1:1:h * 1j, -1:1:w * 1j]
    vign = views.copy()
    for u in range(n):
        for v in range(n):  # a lenslet camera's cos^4 falloff whose centre moves with the view (steep)
            r2 = ((yy - 0.5 * (u - 2) / 2) ** 2 + (xx - 0.5 * (v - 2) / 2) ** 2) / 2
            vign[u, v] = views[u, v] * (1 / (1 + 1.5 * r2) ** 2)[..., None]
    coarse = np.full((h, w), 0.4, np.float32)
    inner = (slice(8, -8), slice(8, -8))
    expected = views[0, 0] * (vign[2, 2] / views[2, 2])

    def error(**kw):
        fixed = flat_field(vign, coarse, _offsets(5), "poly", **kw)
        return float(np.median(np.abs(fixed.views[0, 0][inner] / expected[inner] - 1))), fixed

    one, first = error()
    two, second = error(passes=2)
    quartic, _ = error(passes=2, poly_degree=4)
    assert two < 0.6 * one  # the low-pass ratio's bias, gone in the second pass
    assert quartic < 0.8 * two  # the quartic fits what the quadratic leaves
    assert second.residual_rms == first.residual_rms  # the first pass's evidence is reported
    with pytest.raises(ValueError, match="poly_degree"):
        flat_field(vign, coarse, _offsets(5), "poly", poly_degree=0)
    with pytest.raises(ValueError, match="passes"):
        flat_field(vign, coarse, _offsets(5), "poly", passes=0)
    for bad in ({"photometric_poly_degree": 9}, {"photometric_passes": 0}, {"photometric_passes": 1.5}):
        with pytest.raises(DepthError, match=next(iter(bad))):
            preset("paper", **bad)
    from depth.pipeline import flat_field_options

    assert flat_field_options(preset("paper")) == {"poly_degree": 4, "passes": 2}  # the measured default
    for mode in ("gain", "lowpass", "lowpass_naive", "none"):  # measured once: the second pass is the polynomial's
        assert flat_field_options(preset("paper", photometric=mode))["passes"] == 1
    assert flat_field_options(preset("paper", photometric="lowpass", photometric_passes=2))["passes"] == 2
    assert flat_field_options(preset("paper", photometric_poly_degree=2, photometric_passes=1)) == {
        "poly_degree": 2, "passes": 1}
    whole = preset("paper", photometric_poly_degree=4.0, photometric_passes=2.0)  # integral floats become ints
    assert (whole.photometric_poly_degree, whole.photometric_passes) == (4, 2)
    assert isinstance(whole.photometric_passes, int)


def test_coarse_sweep_finds_the_range_whatever_the_views_gains(rng):
    views = _plane(rng, 1.3)
    for stack in (views, _vignette(views)):
        result = coarse_sweep(stack, _offsets(5))
        lo, hi = result.range_px
        assert lo < 1.3 < hi and hi - lo < 0.8
        assert np.abs(result.disparity[10:-10, 10:-10] - 1.3).max() < 0.1


def test_noise_sigma_is_measured(rng):
    views = _plane(rng, 0.0, n=3, size=96)
    noisy = views + rng.normal(0, 0.02, views.shape).astype(np.float32)
    assert noise_sigma(noisy) == pytest.approx(0.02, rel=0.25)
    assert noise_sigma(views) < 0.006


def test_vignetted_views_give_the_equal_views_map(rng):
    views = _plane(rng, 0.25)
    equal, _, _ = estimate(LightField(views), preset("paper"))
    vign, _, diag = estimate(LightField(_vignette(views)), preset("paper"))
    old, _, _ = estimate(LightField(_vignette(views)), preset("paper", photometric="none"))
    inner = (slice(10, -10), slice(10, -10))
    assert np.abs(equal - 0.25)[inner].max() < 0.03
    assert np.abs(vign - 0.25)[inner].max() < 0.03
    assert np.abs(old - 0.25)[inner].mean() > 2 * np.abs(vign - 0.25)[inner].mean()  # without it, it breaks
    assert diag["range_source"] == "coarse sweep" and diag["disp_min"] < 0.25 < diag["disp_max"]


def test_bad_views_are_named_left_out_or_refused(rng):
    views = _plane(rng, 0.2)
    views[0, 0] = 1.0  # saturated
    views[4, 3] = 0.0  # black
    views[1, 2] = rng.random(views[1, 2].shape).astype(np.float32) ** 8  # unrelated, cannot be matched
    flat = flat_field(views, np.full(views.shape[2:4], 0.2, np.float32), _offsets(5), "poly",
                      weights=saturation_weights(views))
    bad = bad_views(views, None, flat, _offsets(5))
    assert set(bad) >= {(-2, -2), (2, 1)}
    with pytest.warns(DepthWarning, match=r"view \(0, 0\) saturated.*view \(4, 3\) black"):
        disparity, hf, diag = estimate(LightField(views), preset("paper"))
    assert {"2,2", "0,0", "4,3"} & set(diag["excluded_views"]) == {"0,0", "4,3"}
    assert np.abs(disparity - 0.2)[10:-10, 10:-10].mean() < 0.03
    dead = views.copy()
    dead[:, :] = 1.0
    dead[2, 2] = views[2, 2]
    dead[2, 3] = views[2, 3]
    with pytest.raises(DepthError, match="only 1 usable views"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DepthWarning)
        estimate(LightField(dead), preset("paper"))
    dead[2, 2] = 0.0
    with pytest.raises(DepthError, match="centre view is unusable"):
        estimate(LightField(dead), preset("paper"))


def test_hole_filling_modes(rng):
    d = rng.normal(0.0, 0.05, (40, 40)).astype(np.float32)
    smooth = np.zeros_like(d, dtype=bool)
    raised = hole_fill(d, smooth, 2, "raise")
    sym = hole_fill(d, smooth, 2, "symmetric")
    assert raised.mean() > d.mean() + 0.01  # the paper's rule, as read, only raises
    assert abs(sym.mean() - d.mean()) < 0.003 and sym.std() < d.std()
    conf = np.where(rng.random(d.shape) < 0.5, 0.9, 0.1).astype(np.float32)
    by_conf = hole_fill(d, smooth, 2, "confidence", conf)
    assert np.array_equal(by_conf[conf > 0.5], d[conf > 0.5]) and abs(by_conf.mean() - d.mean()) < 0.01
    with pytest.raises(ValueError, match="confidence map"):
        hole_fill(d, smooth, 2, "confidence")


def test_plain_wta_reference_is_the_issues_definition(rng):
    config = preset("plain_wta")
    assert (config.disp_min, config.disp_max, config.n_labels, config.window_radius) == (-1.0, 1.0, 33, 3)
    assert config.cost == "jeon" and not (config.cost_filter or config.graph_cut or config.hole_filling)
    assert config.subpixel and config.photometric == "none"
    disparity, _, diag = estimate(LightField(_plane(rng, 0.3)), config)
    assert diag["label_step_px"] == pytest.approx(2 / 32)
    assert np.abs(disparity - 0.3)[10:-10, 10:-10].mean() < 0.03
    for name in ("jeon", "wta_mu1"):  # the published baselines keep their form, invariance optional
        assert preset(name).photometric == "none" and preset(name, photometric="poly").photometric == "poly"


def test_view_noise_weights_and_scalar_view_weights_in_the_costs(rng):
    from depth.estimation.cost import build_cost_volumes
    from depth.estimation.photometric import view_noise_weights

    views = _plane(rng, 0.3, n=3, size=48)
    noisy = views.copy()
    noisy[0, 0] += rng.normal(0, 0.05, noisy[0, 0].shape).astype(np.float32)
    weights = view_noise_weights(noisy, _offsets(3))
    assert weights[(-1, -1)] < 0.3 and weights[(0, 1)] == 1.0
    labels = np.linspace(-0.5, 0.5, 11)
    plain, _ = build_cost_volumes(views, None, labels, with_mu2=False)
    # equal weights are a plain mean; a zero weight removes the view
    same, _ = build_cost_volumes(views, None, labels, with_mu2=False, view_weights={o: 0.5 for o in _offsets(3)})
    np.testing.assert_allclose(same, plain, rtol=1e-5, atol=1e-7)
    without, _ = build_cost_volumes(views, None, labels, with_mu2=False,
                                    view_offsets=[o for o in _offsets(3) if o != (-1, -1)])
    dropped, _ = build_cost_volumes(views, None, labels, with_mu2=False, view_weights={(-1, -1): 0.0})
    np.testing.assert_allclose(dropped, without, rtol=1e-5, atol=1e-7)
