import json

import numpy as np
import pytest

from depth.estimation.heightfield import load_heightfield_arrays
from depth.lightfield.model import save_lightfield_npz
from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield
from palpation.cli import main


@pytest.fixture(scope="module")
def small_lightfield(tmp_path_factory):
    path = tmp_path_factory.mktemp("lf") / "skin.npz"
    save_lightfield_npz(synthesize_lightfield(SynthConfig(shape=(40, 40), n_views=5, seed=3)), path)
    return path


def test_depth_command_writes_heightfield_preview_mesh_and_diagnostics(small_lightfield, tmp_path, capsys):
    out = tmp_path / "hf.npz"
    status = main(["depth", str(small_lightfield), "-o", str(out), "--mesh", str(tmp_path / "hf.stl"),
                   "--diagnostics", str(tmp_path / "diag.json"), "--disparity-range", "-1.2", "1.2",
                   "--labels", "13", "--shift", "cubic", "--threads", "1", "--view-radius", "1",
                   "--quiet"])
    assert status == 0
    hf, extra = load_heightfield_arrays(out)
    assert hf.shape == (40, 40) and "disparity" in extra
    assert hf.z_std_m is not None and hf.z_std_m.shape == (40, 40) and (hf.z_std_m > 0).all()
    assert extra["disparity"].shape == (40, 40) and np.isfinite(extra["disparity"]).all()
    assert (tmp_path / "hf.png").stat().st_size > 1000 and (tmp_path / "hf.stl").stat().st_size > 1000
    diag = json.loads((tmp_path / "diag.json").read_text())
    assert diag["n_labels"] == 13 and diag["disp_min"] == -1.2 and diag["n_views_matched"] == 8
    assert "metrics_vs_ground_truth" in diag
    text = capsys.readouterr().out
    assert "vs ground truth" in text and "wrote" in text and "median 1σ" in text


def test_depth_command_sweeps_the_range_when_the_file_has_none(small_lightfield, tmp_path, capsys):
    out = tmp_path / "hf.npz"
    assert main(["depth", str(small_lightfield), "-o", str(out), "--no-preview", "--quiet",
                 "--diagnostics", str(tmp_path / "d.json")]) == 0
    diag = json.loads((tmp_path / "d.json").read_text())
    assert diag["range_source"] == "coarse sweep" and diag["n_labels"] >= 25
    assert "coarse sweep" in capsys.readouterr().out


def test_depth_command_errors_are_one_line(small_lightfield, tmp_path, capsys):
    assert main(["depth", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "x.npz")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["depth", str(small_lightfield), "-o", str(tmp_path / "x.txt")]) == 2
    assert "must end in .npz" in capsys.readouterr().err
    assert main(["depth", str(small_lightfield), "-o", str(tmp_path / "x.npz"), "--labels", "1"]) == 2
    assert "n_labels" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_bench_depth_command_writes_markdown_and_json(tmp_path, capsys):
    status = main(["bench-depth", "--size", "48", "--seeds", "1", "--views", "3", "--methods", "wta_mu1", "paper",
                   "--no-shift", "--quiet", "--out-dir", str(tmp_path)])
    assert status == 0
    report = json.loads((tmp_path / "depth_bench.json").read_text())
    summary = report["benchmark"]["summary"]
    assert set(summary) == {"diffuse", "grazing"}
    for light in summary.values():
        assert set(light) == {"wta_mu1", "paper"}
        assert all(0 <= m["badpix_007"] <= 1 for m in light.values())
    text = (tmp_path / "depth_bench.md").read_text()
    assert "| paper |" in text and text.startswith("# Depth benchmark\n\nWritten by `palpate bench-depth")
    assert report["machine"]["cpus"] and report["command"].startswith("palpate bench-depth")
    assert (tmp_path / "depth_bench.png").stat().st_size > 1000


def test_depth_command_reads_a_raw_lytro_picture_end_to_end(tmp_path):
    from depth.synthetic.lenslet import SynthCamera, synthesise_raw, synthetic_lfp, textured_lightfield, write_white_folder

    views = textured_lightfield(9, 48, 52, disparity=0.2, seed=1)
    picture = synthesise_raw(views, SynthCamera(height=360, width=400, noise=0.001, seed=2))
    (tmp_path / "IMG_0001.lfp").write_bytes(synthetic_lfp(picture))
    write_white_folder(tmp_path / "cal", [(picture.white, "SYN0000001", 1040, 480)])
    out = tmp_path / "hf.npz"
    assert main(["depth", str(tmp_path / "IMG_0001.lfp"), "--white-images", str(tmp_path / "cal"),
                 "-o", str(out), "--disparity-range", "-0.6", "0.6", "--no-preview", "--quiet",
                 "--diagnostics", str(tmp_path / "d.json")]) == 0
    _, extra = load_heightfield_arrays(out)
    disparity = extra["disparity"]
    assert abs(float(np.median(disparity[6:-6, 6:-6])) - 0.2) < 0.01  # decoded, then matched
    assert json.loads((tmp_path / "d.json").read_text())["validity_weighted"] is True


def test_depth_command_takes_the_guide_image_option(small_lightfield, tmp_path, capsys):
    out = tmp_path / "g.npz"
    assert main(["depth", str(small_lightfield), "-o", str(out), "--guide", "cgan", "--labels", "9",
                 "--view-radius", "1", "--threads", "1", "--diagnostics", str(tmp_path / "d.json"), "--quiet"]) == 0
    diag = json.loads((tmp_path / "d.json").read_text())
    assert diag["config"]["guide"] == "cgan" and "guide" in diag["stages"]
    assert main(["depth", str(small_lightfield), "-o", str(out), "--guide", "None", "--labels", "9",
                 "--view-radius", "1", "--threads", "1", "--diagnostics", str(tmp_path / "n.json"), "--quiet"]) == 0
    diag = json.loads((tmp_path / "n.json").read_text())
    assert diag["config"]["guide"] is None and "guide" not in diag["stages"]
    assert main(["depth", str(small_lightfield), "-o", str(out), "--guide", "magic", "--quiet"]) == 2
    assert "guide" in capsys.readouterr().err


def test_depth_command_tunes_malloc_before_the_pipeline_only_when_asked(small_lightfield, tmp_path,
                                                                                monkeypatch):
    import depth.estimation.allocator as allocator
    import depth.pipeline as pipeline

    calls = []
    real_tune, real_estimate = allocator.tune_malloc, pipeline.estimate
    monkeypatch.setattr(allocator, "tune_malloc", lambda *a, **k: calls.append(real_tune(*a, **k)) or calls[-1])
    monkeypatch.setattr(pipeline, "estimate", lambda *a, **k: (calls.append("estimate"), real_estimate(*a, **k))[1])
    monkeypatch.delenv(allocator.MALLOC_TUNING_ENV, raising=False)
    args = ["depth", str(small_lightfield), "-o", str(tmp_path / "hf.npz"), "--no-preview", "--quiet",
            "--disparity-range", "-1", "1", "--labels", "5", "--view-radius", "1"]
    assert main(args) == 0
    assert calls[-1] == "estimate" and len(calls) == 2  # tuned once, before the pipeline
    assert not calls[0].applied and allocator.MALLOC_TUNING_ENV in calls[0].reason


def test_depth_command_passes_the_flat_field_degree_and_passes(small_lightfield, tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["depth", str(small_lightfield), "-o", str(out), "--photometric-degree", "4", "--photometric-passes",
                 "2", "--labels", "9", "--view-radius", "1", "--threads", "1", "--no-preview",
                 "--diagnostics", str(tmp_path / "p.json"), "--quiet"]) == 0
    config = json.loads((tmp_path / "p.json").read_text())["config"]
    assert (config["photometric_poly_degree"], config["photometric_passes"]) == (4, 2)
    assert main(["depth", str(small_lightfield), "-o", str(out), "--detail-cost", "luminance", "--labels", "9",
                 "--view-radius", "1", "--threads", "1", "--no-preview", "--diagnostics", str(tmp_path / "l.json"),
                 "--quiet"]) == 0
    assert json.loads((tmp_path / "l.json").read_text())["config"]["subpixel_detail_cost"] == "luminance"
    assert main(["depth", str(small_lightfield), "-o", str(out), "--photometric-passes", "0", "--quiet"]) == 2
    assert "photometric_passes" in capsys.readouterr().err
    # a degree or passes the chosen flat-field would ignore are refused, not silently dropped
    assert main(["depth", str(small_lightfield), "-o", str(out), "--photometric", "none", "--photometric-passes",
                 "2", "--quiet"]) == 2
    assert "photometric_passes" in capsys.readouterr().err
    assert main(["depth", str(small_lightfield), "-o", str(out), "--photometric", "gain", "--photometric-degree",
                 "4", "--quiet"]) == 2
    assert "photometric_poly_degree" in capsys.readouterr().err
