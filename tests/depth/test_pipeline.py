import dataclasses

import numpy as np
import pytest
from scipy import ndimage

from depth.estimation.heightfield import Heightfield
from depth.lightfield.model import LightField, LightFieldError
from depth.pipeline import (DEFAULT_DISPARITY_RANGE, DEFAULT_N_LABELS, DepthConfig, DepthError, disparity_range,
                            disparity_to_height, estimate, label_count, preset)
from depth.estimation.metrics import wrinkle_depth_recovery
from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield, warp_view


def _plane(rng, d, n=5, size=48, grey=False):
    tex = ndimage.gaussian_filter(rng.random((size, size, 3)), (1.0, 1.0, 0))
    tex = ((tex - tex.min()) / np.ptp(tex) * 0.8 + 0.1).astype(np.float32)
    c = n // 2
    disp = np.full((size, size), d, np.float32)
    views = np.stack([np.stack([warp_view(tex, disp, u - c, v - c) for v in range(n)]) for u in range(n)])
    return views.mean(axis=-1) if grey else views


@pytest.mark.parametrize("d, method", [(0.37, "phase"), (-0.52, "phase"), (0.0417, "cubic")])
def test_fronto_parallel_plane_recovered_within_002_px(rng, d, method):
    lf = LightField(_plane(rng, d))
    disparity, hf, diag = estimate(lf, DepthConfig(shift_method=method))
    assert disparity.shape == (48, 48) and disparity.dtype == np.float32
    assert np.abs(disparity - d)[8:-8, 8:-8].max() < 0.02
    assert isinstance(hf, Heightfield) and hf.shape == (48, 48)
    assert set(diag["stages"]) >= {"normalise", "value", "cost", "filter", "confidence", "graph_cut",
                                   "subpixel", "hole_fill", "heightfield"}
    assert all(s["time_s"] >= 0 and s["peak_mib"] >= 0 for s in diag["stages"].values())
    assert diag["eq12_energy"]["graph_cut"] <= diag["eq12_energy"]["wta"] + 1e-9


def _metrics(d, gt, border=6):
    e = (d - gt)[border:-border, border:-border]
    return float(np.mean(e**2)), float(np.mean(np.abs(e) > 0.07))


@pytest.mark.parametrize("light", ["diffuse", "directional"])
def test_full_pipeline_beats_wta_on_generated_skin(light):
    lf = synthesize_lightfield(SynthConfig(shape=(72, 72), n_views=7, light=light, seed=11))
    wta, _, _ = estimate(lf, preset("wta_mu1"))
    full, _, diag = estimate(lf, preset("paper"))
    mse_wta, bad_wta = _metrics(wta, lf.ground_truth)
    mse_full, bad_full = _metrics(full, lf.ground_truth)
    assert mse_full < 0.7 * mse_wta
    assert bad_full < bad_wta
    assert 0 < diag["texture_share"] < 0.6


def test_disparity_range_from_config_metadata_or_default(rng):
    lf = LightField(_plane(rng, 0.0, n=3, size=16))
    assert disparity_range(lf, DepthConfig()) == DEFAULT_DISPARITY_RANGE
    lf.metadata.update(disp_min=-2.0, disp_max=0.5)
    assert disparity_range(lf, DepthConfig()) == (-2.0, 0.5)
    assert disparity_range(lf, DepthConfig(disp_min=-0.3, disp_max=0.3)) == (-0.3, 0.3)
    _, _, diag = estimate(lf, DepthConfig(n_labels=11, graph_cut=False))
    assert diag["label_step_px"] == pytest.approx(0.25)
    assert label_count(lf, DepthConfig()) == DEFAULT_N_LABELS == 25
    lf.metadata["n_labels"] = 41
    assert label_count(lf, DepthConfig()) == 41 and label_count(lf, DepthConfig(n_labels=9)) == 9
    lf.metadata["n_labels"] = "many"
    with pytest.raises(DepthError, match="n_labels"):
        estimate(lf)


def test_heightfield_scale_from_metadata(rng):
    lf = LightField(_plane(rng, 0.2, n=3, size=24), metadata={"depth_per_disparity_m": 1e-4,
                                                             "spacing_m": [2e-5, 3e-5]})
    disparity, hf, _ = estimate(lf)
    assert hf.spacing_m == (2e-5, 3e-5)
    np.testing.assert_allclose(hf.z, disparity_to_height(disparity, 1e-4), atol=1e-9)
    assert not hf.metadata["scale_assumed"]
    d = np.array([[0.0, 1.0], [2.0, 0.5]])
    np.testing.assert_allclose(disparity_to_height(d, 1e-4), [[0, 1e-4], [2e-4, 5e-5]], atol=1e-9)


def test_grey_and_dark_16_bit_light_fields_are_handled(rng):
    grey = _plane(rng, 0.3, size=32, grey=True)
    d_grey, _, _ = estimate(LightField(grey))
    assert np.abs(d_grey - 0.3)[6:-6, 6:-6].max() < 0.03
    # 12-bit data stored in uint16 (max 4095) is dark after /65535: stretched automatically.
    dark = np.round(grey * 4095).astype(np.uint16)
    d_dark, _, diag = estimate(LightField(dark))
    assert diag["exposure_gain"] > 10
    assert np.abs(d_dark - 0.3)[6:-6, 6:-6].max() < 0.03


def test_bad_input_gives_clear_errors(rng):
    with pytest.raises(DepthError, match="LightField"):
        estimate(np.zeros((3, 3, 16, 16, 3)))
    # A single view, even view counts and NaNs never reach the pipeline: LightField refuses them.
    with pytest.raises(LightFieldError, match="more than one view"):
        LightField(np.zeros((1, 1, 16, 16, 3), np.float32))
    with pytest.raises(LightFieldError, match="odd"):
        LightField(np.zeros((8, 8, 16, 16, 3), np.float32))
    nan = np.zeros((3, 3, 16, 16, 3), np.float32)
    nan[1, 1, 2, 2] = np.nan
    with pytest.raises(LightFieldError, match="NaN"):
        LightField(nan)
    with pytest.raises(DepthError, match="max_memory_bytes"):
        estimate(LightField(_plane(rng, 0.0, n=3, size=32)), DepthConfig(max_memory_bytes=1000))
    with pytest.raises(DepthError, match="too small"):
        estimate(LightField(np.zeros((3, 3, 12, 12, 3), np.float32)))
    with pytest.raises(DepthError, match="cost"):
        DepthConfig(cost="census")
    with pytest.raises(DepthError, match="together"):
        DepthConfig(disp_min=-1.0)
    with pytest.raises(DepthError, match="alpha_mu"):
        DepthConfig(alpha_mu=2.0)
    with pytest.raises(DepthError, match="preset"):
        preset("magic")
    with pytest.raises(DepthError, match="threads"):
        DepthConfig(threads=0)
    with pytest.raises(DepthError, match="shift_method"):
        DepthConfig(shift_method="nearest")  # "sinc" is a shift now (issue 15)
    with pytest.raises(DepthError, match="spacing_m"):
        DepthConfig(spacing_m=-1.0)


def test_config_documents_every_parameter():
    fields = {f.name for f in dataclasses.fields(DepthConfig)}
    assert {"alpha_mu1", "alpha_mu2", "alpha_mu", "tau1", "tau2", "n_labels", "lambda1", "lambda2",
            "hole_window", "normalise", "curvature_calibration", "shift_method"} <= fields
    assert DepthConfig().alpha_mu1 == 0.5 and DepthConfig().alpha_mu2 == 0.8
    assert DepthConfig().normalise == "identity" and DepthConfig().hole_window == 2


def test_missing_curvature_calibration_file_is_a_clear_error(rng, tmp_path):
    lf = LightField(_plane(rng, 0.1, n=3, size=16))
    with pytest.raises(ValueError, match="cal.npz: no such calibration file"):
        estimate(lf, DepthConfig(curvature_calibration=str(tmp_path / "cal.npz"), graph_cut=False))


def test_estimate_is_reachable_as_depth_estimate():
    import depth

    assert depth.estimate is estimate and depth.DepthConfig is DepthConfig


def test_curvature_calibration_is_subtracted_from_the_disparity(rng, tmp_path):
    calibrate = pytest.importorskip("depth.lightfield.calibrate")
    cal = calibrate.FieldCurvature(shape=(24, 24), degree=2, reference="affine", exponents=[(2, 0), (0, 2)],
                                   coefficients={"horizontal": np.array([0.05, 0.0]),
                                                 "vertical": np.array([0.0, 0.03])},
                                   delta_o={"horizontal": np.zeros(3), "vertical": np.zeros(3)})
    path = calibrate.save_calibration(cal, tmp_path / "cal.npz")
    lf = LightField(_plane(rng, 0.2, n=3, size=24))
    plain, _, _ = estimate(lf)
    corrected, hf, _ = estimate(lf, DepthConfig(curvature_calibration=str(path)))
    np.testing.assert_allclose(plain - corrected, cal.g("both", (24, 24)), atol=1e-5)
    assert hf.shape == (24, 24)


def test_estimate_is_deterministic_and_reports_progress(rng):
    lf = LightField(_plane(rng, -0.2, n=5, size=24))
    calls = []
    a, _, _ = estimate(lf, DepthConfig(threads=2), progress=lambda stage, f: calls.append((stage, f)))
    b, _, _ = estimate(lf, DepthConfig(threads=2))
    np.testing.assert_array_equal(a, b)
    finished = [stage for stage, f in calls if f == 1.0]
    assert finished[:5] == ["normalise", "coarse", "photometric", "value", "cost"] and finished[-1] == "heightfield"
    assert any(stage == "cost" and 0 < f < 1 for stage, f in calls)  # per-view progress


@pytest.mark.parametrize("field, value", [("lambda1", -1.0), ("lambda2", float("nan")),
                                          ("confidence_quantile", 1.5), ("bradley_t", -0.1),
                                          ("smooth_truncation", -2.0), ("subpixel_zncc_weight", 1.5),
                                          ("subpixel_search_labels", -1)])
def test_optimiser_and_refinement_settings_are_checked_up_front(field, value):
    with pytest.raises(DepthError, match=f"DepthConfig.{field}"):
        DepthConfig(**{field: value})


def test_guide_image_is_a_separate_option_from_the_matched_views(rng):
    """Issue 11: the normaliser of the matching and the guide of the cost-slice filter and texture
    mask are separate DepthConfig options, so each can be measured on its own."""
    lf = LightField(_plane(rng, 0.3, n=3, size=32))
    base, _, _ = estimate(lf, DepthConfig(guide=None), track_memory=False)
    same, _, _ = estimate(lf, DepthConfig(guide="identity"), track_memory=False)
    assert np.array_equal(base, same)  # the input's centre view is the matched one here
    guided, _, diag = estimate(lf, DepthConfig(guide="tan-triggs"), track_memory=False)
    assert "guide" in diag["stages"] and "guide" not in estimate(lf, DepthConfig(guide=None),
                                                                 track_memory=False)[2]["stages"]
    # the matched view is the default guide (the CGAN guide measured worse under diffuse light), and the
    # baselines keep it whatever the default (their published form)
    assert DepthConfig().guide is None
    assert all(preset(name, guide="cgan").guide == "cgan" for name in ("paper", "fast"))
    assert all(preset(name).guide is None for name in ("jeon", "wta_mu1", "plain_wta"))
    assert np.abs(guided - 0.3)[6:-6, 6:-6].max() < 0.05 and not np.array_equal(guided, base)
    with pytest.raises(DepthError, match="guide"):
        DepthConfig(guide="magic")
    with pytest.raises(DepthError, match="normalise"):
        DepthConfig(normalise="magic")


def test_sub_label_refinement_on_c_mu_keeps_the_wrinkles_depth():
    """The ZNCC term's 5x5 windows flatten the relief; refining the cut's labels on C_μ keeps it
    (assets/docs/depth.md, "Detail").  A small realistic-parallax skin light field with the ZNCC
    term on (``zncc_min_size_px=0``): the wrinkle depth (4 px high-pass gain onto the truth's)
    that the refinement on the matched volume loses must come back."""
    lf = synthesize_lightfield(SynthConfig(shape=(64, 64), n_views=5, seed=5))
    old, _, _ = estimate(lf, DepthConfig(zncc_min_size_px=0, subpixel_zncc_weight=None, subpixel_search_labels=0))
    new, _, diag = estimate(lf, DepthConfig(zncc_min_size_px=0))
    assert diag["subpixel_zncc_weight"] == DepthConfig().subpixel_zncc_weight
    depth_old = wrinkle_depth_recovery(old, lf.ground_truth, border=8)
    depth_new = wrinkle_depth_recovery(new, lf.ground_truth, border=8)
    assert depth_old < 0.42 < 0.48 < depth_new
    assert _metrics(new, lf.ground_truth, 8)[0] <= 1.1 * _metrics(old, lf.ground_truth, 8)[0]


def test_the_guide_stretches_only_the_centre_view_as_auto_exposure_does(rng):
    """The guide of a dark light field is the centre view stretched as the matched views are, bit for bit,
    without a stretched copy of every view."""
    from depth.pipeline import _auto_exposure, _exposed_centre_view

    for scale in (0.2, 1.0):  # dark (stretched) and bright (left as it is)
        lf = LightField(_plane(rng, 0.3, n=3, size=24) * np.float32(scale))
        np.testing.assert_array_equal(_exposed_centre_view(lf, True), _auto_exposure(lf, {}).centre_view)
        np.testing.assert_array_equal(_exposed_centre_view(lf, False), lf.centre_view)
    dark = LightField(_plane(rng, 0.3, n=3, size=24) * np.float32(0.2))
    assert not np.array_equal(_exposed_centre_view(dark, True), _exposed_centre_view(dark, False))  # it was stretched
