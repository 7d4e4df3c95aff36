"""The depth benchmarks this file covers write their Markdown report and its JSON beside it."""

import json


def test_normalise_benchmark_writes_its_report(tmp_path):
    from depth.bench.normalise import main

    out = tmp_path / "norm.md"
    assert main(["--size", "40", "--seeds", "11", "--variants", "matching", "guide-cgan", "--lights", "diffuse",
                 "--report", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# Illumination normalisation in the depth pipeline")
    assert "`python -m depth.bench.normalise --size 40" in text and "| matching alone |" in text
    data = json.loads(out.with_suffix(".json").read_text())
    assert data["summary"]["diffuse"]["matching alone"]["mse_x100"] >= 0 and "guide=cgan" in data["summary"]["diffuse"]
    assert data["shift_transfer_of_centre_views"] is None  # 40 px views are too small for the estimate
    assert "load_average" in data["machine"]


def test_illumination_error_benchmark_writes_its_report(tmp_path):
    from depth.bench.illumination_errors import main

    out = tmp_path / "err.md"
    assert main(["--n", "4", "--size", "32", "--quiet", "--report", str(out)]) == 0
    data = json.loads(out.with_suffix(".json").read_text())
    part = data["parts"]["test (held-out renderer)"]
    assert part["variant"] == "heldout" and set(part["fitted_psnr"]) == {"input", "CGAN", "fusion"}
    assert set(part["band_oracle_gain_db"]["CGAN"]) == {"<1 px", "1-2 px", "2-4 px", "4-8 px", ">8 px"}
    assert "| oracle gain 1-2 px |" in out.read_text()


def test_normalise_benchmark_renders_the_held_out_renderer_and_refuses_unknown_lights():
    import pytest

    from depth.bench.normalise import render_scene

    lf = render_scene("heldout", 24, 3, "flash")
    assert lf.views.shape[:2] == (9, 9) and lf.metadata["renderer_variant"] == "heldout"
    with pytest.raises(ValueError, match="light"):
        render_scene("cases-tuned", 24, 1, "directional")


def test_normalise_timing_writes_its_report_and_the_chain_runs_the_generator_once(tmp_path):
    from depth.bench.normalise_timing import main

    out = tmp_path / "timing.md"
    assert main(["--size", "40", "--views", "3", "--variants", "matching", "guide-cgan", "chain-shared",
                 "--report", str(out)]) == 0
    runs = json.loads(out.with_suffix(".json").read_text())["runs"]
    assert runs["matching alone"]["generator_views"] == 0 and runs["guide=cgan"]["generator_views"] == 1
    assert runs["chain (normalise=cgan_shared, guide=cgan)"]["generator_views"] == 1  # normalise and guide share it
    assert "| chain (normalise=cgan_shared, guide=cgan) |" in out.read_text()
