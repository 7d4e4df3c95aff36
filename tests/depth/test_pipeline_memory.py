"""estimated_peak_bytes counts the CGAN generator's passes (a CGAN guide, normalise cgan_shared / cgan)."""

import numpy as np
import pytest

from depth.illumination import cgan
from depth.lightfield.model import LightField
from depth.pipeline import DepthConfig, DepthError, _check_input, estimated_peak_bytes

# few labels, one thread, the OpenCV cost stage: a cost stage smaller than the generator's pass
SMALL_COST = {"compute": "cpu", "cost_backend": "opencv", "n_labels": 4, "threads": 1}


def _lightfield(size=(48, 56), n=3):
    return LightField(views=np.full((n, n, *size, 3), 0.5, np.float32))


def test_the_estimate_grows_by_the_generator_pass_when_the_guide_or_the_shared_correction_use_the_cgan():
    lf = _lightfield()
    plain = estimated_peak_bytes(lf, DepthConfig(**SMALL_COST))
    one_view = cgan.generator_peak_bytes(cgan.cached_generator().config, 48, 56, 1)
    for options in ({"guide": "cgan"}, {"normalise": "cgan_shared"}, {"normalise": "cgan_shared", "guide": "cgan"},
                    {"guide": "fusion"}):
        grown = estimated_peak_bytes(lf, DepthConfig(**SMALL_COST, **options))
        assert grown > plain, options
        assert grown == one_view + 2 * lf.views.nbytes, options  # the stages run one after the other: the larger
    # normalise "cgan" runs the generator on batch_size views at a time
    batch = estimated_peak_bytes(lf, DepthConfig(**SMALL_COST, normalise="cgan", normalise_options={"batch_size": 4}))
    assert batch == cgan.generator_peak_bytes(cgan.cached_generator().config, 48, 56, 4) + 2 * lf.views.nbytes
    # the max_memory_bytes check sees it too
    limit = (plain + one_view) // 2 + 2 * lf.views.nbytes
    _check_input(lf, DepthConfig(**SMALL_COST, max_memory_bytes=limit), 4)
    with pytest.raises(DepthError, match="max_memory_bytes"):
        _check_input(lf, DepthConfig(**SMALL_COST, guide="cgan", max_memory_bytes=limit), 4)


def test_a_cost_stage_larger_than_the_generator_pass_stays_the_estimate():
    lf = _lightfield()
    config = DepthConfig(compute="cpu", cost_backend="opencv", n_labels=64, threads=2)
    assert estimated_peak_bytes(lf, DepthConfig(**{**vars(config), "guide": "cgan"})) == estimated_peak_bytes(lf, config)


def test_generator_peak_bytes_follows_the_widths_and_the_views():
    config = cgan.GeneratorConfig()  # widths 16, 32, 64, 64
    one = cgan.generator_peak_bytes(config, 380, 380)
    assert one == int(np.ceil(4 * (cgan.GENERATOR_FLOATS_PER_CHANNEL_PX * 48 + cgan.GENERATOR_FLOATS_PER_PX)
                              * 380 * 380)) + cgan.GENERATOR_FIXED_BYTES
    assert 80 * 2**20 < one < 90 * 2**20  # the bundled generator on one 380² view: 83 MiB measured
    four = cgan.generator_peak_bytes(config, 380, 380, 4) - cgan.GENERATOR_FIXED_BYTES
    assert abs(four - 4 * (one - cgan.GENERATOR_FIXED_BYTES)) <= 4  # activations per view (rounding: a byte each)
    wide = cgan.GeneratorConfig(base_width=32, max_width=64)
    assert cgan.generator_peak_bytes(wide, 380, 380) > one


def test_the_memory_bench_measures_a_pass_near_the_estimate():
    """One small fresh-process measurement (depth.bench.cgan_memory): the formula is within 25 %."""
    from depth.bench.cgan_memory import run_cases, to_markdown

    result = run_cases([("held-out", "bundled", "single", 160, 128, 1)], glibc_cases=(), progress=False)
    (row,) = result["rows"]
    assert row["measured_bytes"] > 4 * 3 * 160 * 128  # more than the view itself
    assert 0.75 < row["estimate_over_measured"] < 1.25
    assert "| held-out | bundled | single | 160x128 |" in to_markdown(result)
