"""Cast shadows (depth.estimation.texture_confidence): dark untextured pixels are masked and filled by a plane."""

import numpy as np
import pytest

from depth.estimation.texture_confidence import apply_data_confidence, fill_from_confident, shadow_confidence
from depth.pipeline import DepthConfig, DepthError

SIZE = 64
SIGMA = 0.004  # noise of the lit part
EDGE = 12  # shadow width (px): within the reach of the fill's largest scale at this size (8 px)


def _scene(seed: int = 0):
    """A lit, textured view whose left ``EDGE`` columns lie in shadow (dark, only noise), and a sloping disparity."""
    rng = np.random.default_rng(seed)
    texture = 0.5 + 0.1 * rng.standard_normal((SIZE, SIZE))
    view = texture + SIGMA * rng.standard_normal((SIZE, SIZE))
    shadow = np.zeros((SIZE, SIZE), bool)
    shadow[:, :EDGE] = True
    view[shadow] = 0.03 + 0.0015 * rng.standard_normal(int(shadow.sum()))  # ambient only: no texture above noise
    xx = np.arange(SIZE, dtype=np.float32)[None, :].repeat(SIZE, 0)
    truth = 0.01 * xx - 0.3  # a slope that goes on falling into the shadow
    return np.repeat(view[..., None], 3, -1).astype(np.float32), shadow, truth.astype(np.float32)


def test_the_mask_finds_the_dark_untextured_pixels_and_leaves_lit_ones_alone():
    view, shadow, _ = _scene()
    weight, shadow_sigma = shadow_confidence(view, sigma=0.02)  # a global σ too large for the shadow, as measured
    assert weight[:, EDGE + 3:].min() == 1.0  # lit texture: untouched
    assert np.mean(weight[:, :EDGE - 3] < 0.5) > 0.9
    assert shadow_sigma < 0.004  # the shadow's own noise, not the global σ
    # a dark region *with* texture above its noise keeps its vote
    rng = np.random.default_rng(1)
    textured = view.copy()
    stripes = 0.01 * np.sin(2 * np.pi * np.arange(SIZE) / 6.0)[:, None]  # smooth texture, above the noise
    textured[:, :EDGE] = (0.03 + stripes + 0.0015 * rng.standard_normal((SIZE, EDGE)))[..., None]
    assert np.mean(shadow_confidence(textured, sigma=0.02)[0][:, :EDGE - 3] < 0.5) < 0.2


def test_the_plane_fill_continues_the_slope_into_the_shadow_and_changes_nothing_else():
    view, shadow, truth = _scene()
    weight, _ = shadow_confidence(view, sigma=0.02)
    rng = np.random.default_rng(2)
    estimate = truth + 0.002 * rng.standard_normal(truth.shape).astype(np.float32)
    # in the shadow the data term says nothing: Eq. 12's fill leaves the boundary's value there (a constant)
    edge = EDGE
    estimate[:, :edge] = estimate[:, edge:edge + 1]
    inner = (slice(4, -4), slice(4, edge - 2))
    before = np.sqrt(np.mean((estimate - truth)[inner] ** 2))
    filled = fill_from_confident(estimate, weight)
    after = np.sqrt(np.mean((filled - truth)[inner] ** 2))
    assert before > 0.03  # the constant fill's bias: ~0.06 px over 12 px of slope
    assert after < 0.5 * before  # measured 0.017 against 0.058 px; a zeroth-order (mean) fill: 0.081
    assert np.array_equal(filled[weight >= 1.0], estimate[weight >= 1.0])


def test_a_shadow_wider_than_the_widest_window_keeps_the_map_instead_of_sinking_to_zero():
    # no confident pixel within reach of the far side: the plane is undefined there, not 0
    h = w = 380
    d = np.tile((1.5 + 0.002 * np.arange(w, dtype=np.float32))[None, :], (h, 1))
    weight = np.ones((h, w), np.float32)
    weight[:, :171] = 0.0
    out = fill_from_confident(d, weight)
    assert np.allclose(out[:, :40], d[:, :40])  # beyond the reach: left as it was
    assert out[:, :171].min() > 1.4  # nowhere pulled towards disparity 0 (the former fallback)
    assert np.array_equal(out[:, 171:], d[:, 171:])  # confident pixels untouched
    # weights all below one half steer no plane: the map comes back as it is, not halved
    flat = np.full((8, 8), 5.0, np.float32)
    assert np.array_equal(fill_from_confident(flat, np.full((8, 8), 0.4, np.float32)), flat)


def test_without_shadows_nothing_changes_and_the_data_term_scales_only_where_asked():
    rng = np.random.default_rng(3)
    view = (0.5 + 0.1 * rng.standard_normal((SIZE, SIZE, 3))).astype(np.float32)
    weight, _ = shadow_confidence(view, sigma=SIGMA)
    assert weight.min() == 1.0
    disparity = rng.standard_normal((SIZE, SIZE)).astype(np.float32)
    assert np.array_equal(fill_from_confident(disparity, weight), disparity)
    volume = rng.random((5, 4, 4)).astype(np.float32)
    w = np.ones((4, 4), np.float32)
    w[0, 0] = 0.0
    scaled = apply_data_confidence(volume, w)
    assert np.all(scaled[:, 0, 0] == 0) and np.array_equal(scaled[:, 1:], volume[:, 1:])


def test_bad_parameters_are_one_line_errors():
    view, _, _ = _scene()
    with pytest.raises(ValueError, match="sigma"):
        shadow_confidence(view, sigma=0.0)
    with pytest.raises(ValueError, match="dark_level"):
        shadow_confidence(view, sigma=0.01, dark_level=1.5)
    with pytest.raises(ValueError, match="weight shape"):
        fill_from_confident(np.zeros((4, 4)), np.ones((3, 3)))
    with pytest.raises(DepthError, match="shadow_dark_level"):
        DepthConfig(shadow_dark_level=0.0)


def test_the_pipeline_changes_only_shadowed_pixels_and_nothing_under_diffuse_light():
    from dataclasses import replace

    from depth.bench.cases import make_scene, scene_config
    from depth.pipeline import estimate, preset
    from depth.synthetic.lightfield import synthesize_lightfield

    low = synthesize_lightfield(replace(scene_config("tuned", 1, "vignetted", "grazing", 64, 5),
                                        grazing_elevation_deg=10.0))
    on, _, diag = estimate(low, preset("paper"), track_memory=False)
    off, _, _ = estimate(low, preset("paper", shadow_fill=False), track_memory=False)
    weight, _ = shadow_confidence(low.centre_view, diag["noise_sigma"])
    assert diag["shadow"]["low_share"] > 0.02 and "shadow_fill" in diag["stages"]
    changed = on != off
    assert changed.any() and not changed[weight >= 1.0].any()
    diffuse = make_scene("tuned", 1, "vignetted", "diffuse", 64, 5)
    _, _, diag_d = estimate(diffuse, preset("paper"), track_memory=False)
    # no pixel is dark: the mask is all ones, the fill does not run, the map is the one without it
    assert diag_d["shadow"]["low_share"] == 0.0 and "shadow_fill" not in diag_d["stages"]


def test_fill_from_confident_refuses_scales_that_would_never_end():
    d = np.zeros((16, 16), np.float32)
    w = np.ones((16, 16), np.float32)
    w[4:8, 4:8] = 0.0
    for bad in ({"first_sigma_px": 0.0}, {"max_scale_share": 0.0}, {"min_certainty": 0.0}, {"min_certainty": 1.5}):
        with pytest.raises(ValueError, match="fill_from_confident"):
            fill_from_confident(d, w, **bad)
