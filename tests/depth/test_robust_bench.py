"""Bounds of issue 10's benchmarks on small cases (64² px, 5x5 views); the full runs are reports."""

import numpy as np
import pytest

from depth.bench.cases import make_scene, scene_config, scene_metrics
from depth.bench.robust import lighting_summary, run_method


@pytest.fixture(scope="module")
def lit_maps():
    maps, metrics = {}, {}
    for light in ("diffuse", "flash", "grazing"):
        lf = make_scene("tuned", 1, "vignetted", light, 64, 5)
        maps[light], metrics[light] = run_method(lf, "paper")
    return maps, metrics


def test_paired_lighting_bounds_on_a_small_case(lit_maps):
    summary = lighting_summary(*lit_maps)
    # measured 0.53 / 0.52 (flash / grazing) and 0.029 / 0.021 px; the targets are 1.5x and 0.04 px
    assert max(summary["mse_ratio_to_diffuse"].values()) <= 1.5
    assert max(summary["map_rms_diff_px"].values()) <= 0.04
    assert set(summary["map_rms_diff_px"]) == {"diffuse-flash", "diffuse-grazing", "flash-grazing"}


def test_vignetted_views_stay_close_and_the_published_costs_do_not():
    equal = make_scene("tuned", 1, "equal", "diffuse", 64, 5)
    vign = make_scene("tuned", 1, "vignetted", "diffuse", 64, 5)
    mse_equal = run_method(equal, "paper")[1]["mse_x100"]
    mse_vign = run_method(vign, "paper")[1]["mse_x100"]
    published = run_method(vign, "paper", photometric="none", shift_method="phase", tau_from_noise=False,
                           zncc_weight=0.0)[1]
    zncc_only = run_method(vign, "paper", photometric="none", shift_method="phase", tau_from_noise=False,
                           zncc_min_size_px=0)[1]  # 64² px views: below the default's size for the term
    assert mse_vign < 0.2 and mse_vign < 1.3 * mse_equal  # measured 0.129 and 0.131 (phase shift, small views)
    assert published["mse_x100"] > 10 * mse_vign  # blobs at the lowest label without the flat-field
    # the ZNCC term alone (no flat-field) is gain-invariant too: measured 0.125, the published costs 1.3
    assert zncc_only["mse_x100"] < 2 * mse_vign


def test_held_out_scenes_differ_from_the_tuned_ones_in_skin_camera_and_light():
    tuned = scene_config("tuned", 1, "vignetted", "grazing")
    held = scene_config("held_out", 101, "vignetted", "grazing")
    assert held.seed != tuned.seed and held.skin != tuned.skin
    assert held.camera.view_angle_step_deg != tuned.camera.view_angle_step_deg
    assert held.grazing_elevation_deg != tuned.grazing_elevation_deg
    with pytest.raises(ValueError, match="unknown camera case"):
        scene_config("tuned", 1, "fisheye")


def test_scene_metrics_report_height_in_micrometres():
    truth = np.zeros((40, 40))
    estimate = truth + 0.2 + 0.01 * np.random.default_rng(0).standard_normal(truth.shape)
    m = scene_metrics(estimate, truth, depth_per_disparity_m=1e-3)
    assert m["height_rms_um"] == pytest.approx(10.0, rel=0.15)  # the offset is removed, the 0.01 px spread stays
    assert m["mse_x100"] == pytest.approx(100 * 0.2**2, rel=0.02)


def test_z_std_covers_about_two_thirds_of_the_errors_on_a_small_case():
    from depth.pipeline import estimate, preset

    lf = make_scene("held_out", 101, "vignetted", "diffuse", 96, 9)  # the calibration's size; never fitted on
    disparity, hf, diag = estimate(lf, preset("paper"))
    assert diag["uncertainty_calibrated"]
    sigma_px = hf.z_std_m / hf.metadata["depth_per_disparity_m"]
    inner = (slice(15, -15), slice(15, -15))
    within = np.mean(np.abs(disparity - lf.ground_truth)[inner] <= sigma_px[inner])
    assert 0.5 < within < 0.85  # calibrated for 0.683 on the tuned scenes; the report has 0.71 here
    assert hf.z_std_m.dtype == np.float32 and (hf.z_std_m > 0).all()


def test_lytro_agreement_helpers_are_distinct():
    """The map agreement (numbers) and the report's sentence about it are two helpers: one shadowed
    the other, so the Lytro check failed on its first agreement."""
    from depth.bench.photometric import _agreement, _agreement_sentence

    rng = np.random.default_rng(0)
    a = rng.random((40, 40))
    same = _agreement(a, a.copy(), border=5)
    assert same["spearman"] == pytest.approx(1.0) and same["median_abs_diff_px"] == 0.0 and same["identical"]
    assert _agreement_sentence("A against B", same).startswith("A against B")


def test_true_view_gains_replay_the_renderers_vignetting_exposure_and_balance():
    """Without noise, a vignetted view divided by its true gain is the equal camera's view over
    its own gain (to 8-bit rounding); a wrong replay of the exposure jitter (±5 %) would show."""
    from dataclasses import replace

    from depth.bench.cases import scene_config, true_view_gains
    from depth.synthetic.lightfield import synthesize_lightfield

    configs = {}
    for case in ("equal", "vignetted"):
        config = scene_config("tuned", 1, case, "diffuse", size=32, n_views=5)
        configs[case] = replace(config, camera=replace(config.camera, noise_gain=0.0, noise_floor=0.0,
                                                       white_balance_jitter=0.03))
    flat = {case: synthesize_lightfield(c).views.astype(np.float64) / true_view_gains(c) for case, c in configs.items()}
    bright = flat["equal"] > 0.2  # 8-bit rounding is a small share of these values
    rel = np.abs(flat["vignetted"] - flat["equal"])[bright] / flat["equal"][bright]
    assert np.median(rel) < 0.01 and np.percentile(rel, 99) < 0.04
    for case in ("lenslet", "devignetted"):
        with pytest.raises(ValueError, match="devignetted"):
            true_view_gains(scene_config("tuned", 1, case, size=32, n_views=5))
