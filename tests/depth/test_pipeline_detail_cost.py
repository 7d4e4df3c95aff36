"""The C_μ of the detail-keeping sub-label refinement (DepthConfig.subpixel_detail_cost)."""

from __future__ import annotations

import numpy as np
import pytest

from depth.lightfield.model import LightField
from depth.pipeline import DepthConfig, DepthError, estimate, estimated_peak_bytes
from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield


@pytest.fixture(scope="module")
def scene() -> LightField:
    return synthesize_lightfield(SynthConfig(shape=(96, 96), n_views=5, seed=3))


def _with_validity(lf: LightField) -> LightField:
    validity = np.ones(lf.views.shape[:4], np.float32)
    validity[0, 0] = validity[-1, -1] = 0.5  # a lenslet decoder's dim corner views
    return LightField(views=lf.views, metadata=lf.metadata, ground_truth=lf.ground_truth, validity=validity)


def test_auto_refines_decoded_lenslet_views_on_the_grey_image_only(scene):
    fast = dict(n_labels=9, threads=1, uncertainty=False)
    _, _, plain = estimate(scene, DepthConfig(**fast), track_memory=False)
    assert plain["subpixel_detail_cost"] == "c_mu"
    decoded = _with_validity(scene)
    auto, _, diag = estimate(decoded, DepthConfig(**fast), track_memory=False)
    assert diag["subpixel_detail_cost"] == "luminance"
    chosen, _, _ = estimate(decoded, DepthConfig(subpixel_detail_cost="luminance", **fast), track_memory=False)
    colour, _, _ = estimate(decoded, DepthConfig(subpixel_detail_cost="c_mu", **fast), track_memory=False)
    np.testing.assert_array_equal(auto, chosen)
    assert np.abs(auto - colour).max() > 0  # the refinement saw another volume
    # the estimate counts the grey C_μ's sum and volumes
    assert (estimated_peak_bytes(decoded, DepthConfig(**fast))
            > estimated_peak_bytes(decoded, DepthConfig(subpixel_detail_cost="c_mu", **fast)))


def test_a_detail_cost_it_cannot_compute_is_a_clear_error(scene):
    with pytest.raises(DepthError, match="subpixel_detail_cost"):
        DepthConfig(subpixel_detail_cost="chroma")
    with pytest.raises(DepthError, match="batched cost stage"):
        estimate(scene, DepthConfig(subpixel_detail_cost="luminance", shift_method="linear", n_labels=5, threads=1),
                 track_memory=False)


def test_luminance_refuses_the_opencv_path_before_any_stage_and_auto_falls_back(scene):
    decoded = _with_validity(scene)
    with pytest.raises(DepthError, match="cost_backend 'torch'"):
        estimate(decoded, DepthConfig(subpixel_detail_cost="luminance", cost_backend="opencv", n_labels=5, threads=1),
                 track_memory=False)
    _, _, diag = estimate(decoded, DepthConfig(cost_backend="opencv", n_labels=5, threads=1, uncertainty=False),
                          track_memory=False)
    assert diag["subpixel_detail_cost"] == "c_mu"  # auto: the OpenCV path has no grey C_μ


def test_luminance_with_the_uncertainty_halves_and_the_estimate(scene):
    decoded = _with_validity(scene)
    disparity, hf, diag = estimate(decoded, DepthConfig(n_labels=9, threads=1), track_memory=False)
    assert diag["subpixel_detail_cost"] == "luminance"
    assert hf.z_std_m is not None and np.isfinite(hf.z_std_m).all() and np.isfinite(disparity).all()
    assert diag["photometric"]["poly_degree"] == 4 and diag["photometric"]["passes"] == 2  # what ran, recorded
