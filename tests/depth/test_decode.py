"""depth.lightfield.lenslet_grid + depth.lightfield.decode against the raw lenslet synthesiser (known truth)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from depth.lightfield import lenslet_grid
from depth.lightfield.decode import DecodeError, DecodeOptions, decode_lenslet
from depth.lightfield.lenslet_grid import GridFitError, LensletGrid, fit_lenslet_grid, lenslet_grid_for
from depth.synthetic.lenslet import SynthCamera, synthesise_raw, textured_lightfield


@pytest.fixture(scope="module")
def source_views() -> np.ndarray:
    # 13 views: the lenslet disc (radius 5.5 view steps at this pitch) sees angles beyond the
    # decoded 9x9, so the source must have them (the synthesiser clamps outside)
    return textured_lightfield(13, 80, 90, disparity=0.3, seed=3)


@pytest.fixture(scope="module")
def synthetic(source_views):
    camera = SynthCamera(height=640, width=720, pitch_px=10.38, rotation_rad=2.3e-3,
                         offset_xy=(0.31, -0.27), noise=0.002, seed=5)
    return synthesise_raw(source_views, camera)


def _grid_error(fitted: LensletGrid, truth: LensletGrid) -> float:
    """Largest distance (px) between true lenslet centres on the sensor and the fitted ones."""
    h, w = truth.image_shape
    ii, jj = np.meshgrid(np.arange(-60, 61), np.arange(-60, 61), indexing="ij")
    tx, ty = truth.centres(ii, jj)
    inside = (tx > 0) & (tx < w - 1) & (ty > 0) & (ty < h - 1)
    fi, fj = fitted.nearest(tx[inside], ty[inside])
    fx, fy = fitted.centres(fi, fj)
    return float(np.max(np.hypot(fx - tx[inside], fy - ty[inside])))


def test_synthesiser_is_deterministic(source_views):
    camera = SynthCamera(height=200, width=220, noise=0.01, seed=9)
    a, b = synthesise_raw(source_views, camera), synthesise_raw(source_views, camera)
    assert np.array_equal(a.raw, b.raw) and np.array_equal(a.white, b.white)


@pytest.mark.parametrize("camera", [
    SynthCamera(height=640, width=720, pitch_px=10.38, rotation_rad=2.3e-3, offset_xy=(0.31, -0.27),
                noise=0.002, seed=5),
    SynthCamera(height=600, width=600, pitch_px=9.71, rotation_rad=-8.6e-4, offset_xy=(-0.44, 0.12),
                bayer="GRBG", noise=0.002, seed=6),
], ids=["f01-like", "rotated-other-pitch"])
def test_grid_recovered_within_five_hundredths_of_a_pixel(source_views, camera):
    synthetic = synthesise_raw(source_views, camera)
    grid = fit_lenslet_grid(synthetic.white)
    assert grid.pitch_px == pytest.approx(camera.pitch_px, abs=0.01)
    assert grid.rotation_rad == pytest.approx(camera.rotation_rad, abs=2e-4)
    assert grid.row_spacing_px == pytest.approx(camera.pitch_px * math.sqrt(3) / 2, abs=0.01)
    assert _grid_error(grid, synthetic.grid) < 0.05


def test_grid_cache_in_memory_and_on_disk(synthetic, tmp_path, monkeypatch):
    first = lenslet_grid_for(synthetic.white, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("lenslet-grid-*.json"))) == 1
    lenslet_grid._MEMORY_CACHE.clear()

    def refuse(*args, **kwargs):
        raise AssertionError("refitted although cached")

    monkeypatch.setattr(lenslet_grid, "fit_lenslet_grid", refuse)
    assert lenslet_grid_for(synthetic.white, cache_dir=tmp_path) == first  # from disk
    assert lenslet_grid_for(synthetic.white) is lenslet_grid_for(synthetic.white)  # from memory


def _psnr_table(lf, synthetic, source_views) -> np.ndarray:
    meta = lf.metadata["decode"]
    n_views = lf.views.shape[0]
    h, w = lf.views.shape[2:4]
    yc, xc = synthetic.source_centre
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    sy = yc + meta["lenslet_row0"] + yy
    sx = xc + meta["row_coord0"] / meta["row_ratio"] + xx
    inside = (sy >= 3) & (sy <= source_views.shape[2] - 4) & (sx >= 3) & (sx <= source_views.shape[3] - 4)
    assert inside.sum() > 0.6 * inside.size
    table = np.zeros((n_views, n_views))
    c, cs = n_views // 2, source_views.shape[0] // 2
    for u in range(n_views):
        for v in range(n_views):
            src = source_views[u - c + cs, v - c + cs]
            ref = np.stack([ndimage.map_coordinates(src[..., k], [sy, sx], order=1) for k in range(3)], -1)
            mse = float(np.mean((lf.views[u, v][inside] - ref[inside]) ** 2))
            table[u, v] = 10 * math.log10(1.0 / mse)
    return table


def test_decoded_views_match_source_views(synthetic, source_views, record_property):
    camera = synthetic.camera
    lf = decode_lenslet(synthetic.raw, synthetic.white, bayer=camera.bayer, black=camera.black,
                        white_level=camera.white_level)
    assert lf.views.shape[:2] == (9, 9)
    assert lf.metadata["decode"]["pitch_px"] == pytest.approx(camera.pitch_px, abs=0.01)
    psnr = _psnr_table(lf, synthetic, source_views)
    record_property("psnr_db", psnr.round(1).tolist())
    print("decoded-vs-source PSNR (dB):\n", psnr.round(1))
    inner = psnr[1:8, 1:8]
    assert inner.min() > 45.0, psnr.round(1)      # views well inside the lenslet disc
    assert psnr.min() > 28.0, psnr.round(1)       # the square's corners reach the disc's edge
    # validity: the corners of the square of views are weaker than the centre
    valid = lf.validity.mean(axis=(2, 3))
    assert valid[4, 4] > 0.9 and valid[0, 0] < 0.3 * valid[4, 4]


def test_decoded_light_field_keeps_the_source_disparity(synthetic):
    """EPI slopes of the decoded views equal the source's 0.3 px: sign, scale and the
    lenslet-aware demosaic (OpenCV's leaks neighbouring lenslets into the outer views)."""
    from depth.lightfield.calibrate import epi_slopes

    camera = synthetic.camera
    medians = {}
    for demosaic in ("lenslet", "EA"):
        lf = decode_lenslet(synthetic.raw, synthetic.white, bayer=camera.bayer, black=camera.black,
                            white_level=camera.white_level, options=DecodeOptions(n_views=9, demosaic=demosaic))
        for direction, (slope, energy) in epi_slopes(lf, brightness_sigma=16).items():
            ok = energy > np.quantile(energy, 0.5)
            ok[:6] = ok[-6:] = False
            ok[:, :6] = ok[:, -6:] = False
            medians[demosaic, direction] = float(np.median(slope[ok]))
    print("decoded 9x9 EPI slopes (true 0.3 px):", {k: round(v, 4) for k, v in medians.items()})
    for direction in ("horizontal", "vertical"):
        assert medians["lenslet", direction] == pytest.approx(0.3, abs=0.012)
        assert abs(medians["lenslet", direction] - 0.3) < abs(medians["EA", direction] - 0.3)


@pytest.mark.parametrize("bayer", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_colour_survives_each_bayer_pattern(bayer):
    colour = np.array([0.8, 0.45, 0.2], np.float32)
    views = np.broadcast_to(colour, (9, 9, 40, 40, 3)).copy()
    camera = SynthCamera(height=300, width=300, bayer=bayer)
    synthetic = synthesise_raw(views, camera)
    lf = decode_lenslet(synthetic.raw, synthetic.white, bayer=bayer, black=camera.black,
                        white_level=camera.white_level, options=DecodeOptions(n_views=5))
    np.testing.assert_allclose(lf.centre_view[4:-4, 4:-4].mean(axis=(0, 1)), colour, atol=0.01)


def test_forced_view_count_and_bad_options(synthetic):
    camera = synthetic.camera
    lf = decode_lenslet(synthetic.raw, synthetic.white, bayer=camera.bayer, black=camera.black,
                        white_level=camera.white_level, options=DecodeOptions(n_views=7))
    assert lf.views.shape[:2] == (7, 7)
    with pytest.raises(DecodeError, match="exceeds"):
        decode_lenslet(synthetic.raw, synthetic.white, black=camera.black, white_level=camera.white_level,
                       options=DecodeOptions(n_views=13))
    with pytest.raises(DecodeError, match="odd"):
        decode_lenslet(synthetic.raw, synthetic.white, options=DecodeOptions(n_views=8))
    with pytest.raises(DecodeError, match="bayer"):
        decode_lenslet(synthetic.raw, synthetic.white, bayer="RGBG")


def test_white_image_of_another_size_is_refused(synthetic):
    with pytest.raises(DecodeError, match="another camera"):
        decode_lenslet(synthetic.raw, synthetic.white[:-2])


def test_white_image_of_a_camera_with_another_grid_is_refused(source_views, synthetic):
    """Same sensor size, different lenslet array: the picture's gaps do not line up."""
    camera = synthetic.camera
    for other in (SynthCamera(height=640, width=720, offset_xy=(3.1, 2.2)),
                  SynthCamera(height=640, width=720, pitch_px=9.3, rotation_rad=0.01)):
        white = synthesise_raw(source_views[:, :, :40, :40], other).white
        with pytest.raises(DecodeError, match="white image of another camera"):
            decode_lenslet(synthetic.raw, white, bayer=camera.bayer, black=camera.black,
                           white_level=camera.white_level)
    lf = decode_lenslet(synthetic.raw, synthetic.white, bayer=camera.bayer, black=camera.black,
                        white_level=camera.white_level, options=DecodeOptions(n_views=3))
    assert lf.metadata["decode"]["gap_brightness"] < 0.05


def test_white_image_without_lenslets_is_refused(rng):
    with pytest.raises(GridFitError):
        fit_lenslet_grid(np.zeros((300, 300), np.uint16))
    with pytest.raises(GridFitError):
        fit_lenslet_grid(rng.integers(0, 4096, (300, 300)).astype(np.uint16))


def test_decode_benchmark_runs_and_reports(tmp_path):
    from depth.bench.decode import main

    out = tmp_path / "bench.md"
    assert main(["--size", "260", "--repeat", "1", "--demosaic", "lenslet", "--report", str(out)]) == 0
    import json

    text = out.read_text()
    assert text.startswith("# Raw lenslet decode") and "`python -m depth.bench.decode --size 260" in text
    assert "| decode, best of the repeats (s) |" in text and "`demosaic=lenslet`" in text
    report = json.loads(out.with_suffix(".json").read_text())
    result = report["runs"]["lenslet"]
    assert result["decode_s_best"] > 0 and result["rss_peak_mib"] > 0 and "load_average" in report["machine"]
    assert result["pitch_px"] == pytest.approx(report["pitch_true_px"], abs=0.02)
    assert result["output_shape"][:2] == [9, 9]
    assert result["opencv_demosaic_s_best"] > 0 and result["decode_over_opencv_demosaic"] > 0


def test_lenslet_demosaic_is_bilinear_inside_and_never_crosses_lenslets(rng):
    from depth.lightfield.demosaic import demosaic_lenslet, demosaic_opencv

    mosaic = rng.random((32, 40)).astype(np.float32)
    one = np.zeros((32, 40), np.int32)
    out = np.empty((32, 40, 3), np.float32)
    completeness = demosaic_lenslet(mosaic, np.ones((32, 40), bool), one, "BGGR", out, strip_rows=10)
    reference = demosaic_opencv(mosaic, "BGGR", "bilinear")
    np.testing.assert_allclose(out[2:-2, 2:-2], reference[2:-2, 2:-2], atol=2e-4)
    assert completeness[2:-2, 2:-2].min() == pytest.approx(1.0)
    # two lenslets side by side: the left one's colours never see the right one's values
    two = np.where(np.arange(40)[None, :] < 20, 0, 1).repeat(32, axis=0).astype(np.int32)
    bright_right = np.where(two == 1, 1.0, 0.2).astype(np.float32)
    demosaic_lenslet(bright_right, np.ones((32, 40), bool), two, "RGGB", out)
    assert np.allclose(out[:, :20], 0.2) and np.allclose(out[:, 20:], 1.0)


def test_strip_threads_give_the_same_bits(rng):
    """The demosaic's strips run on all cores; the result does not depend on the thread count."""
    from depth.lightfield.demosaic import demosaic_lenslet

    mosaic = rng.random((64, 50)).astype(np.float32)
    labels = (np.arange(64)[:, None] // 7 * 100 + np.arange(50)[None, :] // 6).astype(np.int32)
    usable = rng.random((64, 50)) > 0.1
    outs = []
    for workers in (1, 3):
        out = np.empty((64, 50, 3), np.float32)
        outs.append((demosaic_lenslet(mosaic, usable, labels, "GRBG", out, strip_rows=10, workers=workers), out))
    assert np.array_equal(outs[0][0], outs[1][0]) and np.array_equal(outs[0][1], outs[1][1])


def test_decode_target_row_says_met_not_met_or_loaded():
    """The decode report's target row: met under 2 s, not met on an idle machine, undecided on a loaded one."""
    from depth.bench.decode import targets

    def result(best, load):
        return {"size": 3280, "repeat": 2, "load_average_start": [load, 0.0, 0.0],
                "runs": {"lenslet": {"decode_s_best": best, "decode_cpu_s_best": 2.5}}}

    assert [row[2] for row in targets(result(1.8, 3.0))] == [True]
    assert [row[2] for row in targets(result(2.3, 0.2))] == [False]
    assert [row[2] for row in targets(result(2.3, 3.0))] == [None]
    assert targets({**result(1.0, 0.0), "size": 260}) == []
