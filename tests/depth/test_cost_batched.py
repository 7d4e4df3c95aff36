"""The batched (torch) cost stage equals the OpenCV reference; its device choice and memory plan."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from depth.estimation.cost import build_cost_volumes, combine_costs, value_channel
from depth.estimation.cost_batched import (BatchPlan, ComputeError, batched_cost_bytes, build_cost_volumes_batched,
                                           plan_batches, resolve_device)


def _views(rng, n=5, size=40):
    tex = ndimage.gaussian_filter(rng.random((size + 8, size + 8, 3)), (1.2, 1.2, 0)).astype(np.float32)
    tex = (tex - tex.min()) / np.ptp(tex)
    c = n // 2
    # a slanted plane: each view is the texture shifted by its disparity (0.2 .. 0.5 px)
    views = np.stack([np.stack([ndimage.shift(tex, (0.35 * (u - c), 0.35 * (v - c), 0), order=3, mode="reflect")
                                for v in range(n)]) for u in range(n)])[:, :, 4:-4, 4:-4]
    values = np.stack([[value_channel(views[u, v]) for v in range(n)] for u in range(n)])
    validity = np.clip(ndimage.gaussian_filter(rng.random(views.shape[:4]), (0, 0, 3, 3)) * 4 - 1.5, 0, 1)
    return views.astype(np.float32), values, validity.astype(np.float32)


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("mu2,gradient_norm", [(True, "squared"), (False, "squared"), (False, "absolute")])
def test_batched_equals_reference(rng, weighted, mu2, gradient_norm):
    views, values, validity = _views(rng)
    disp = np.linspace(-1.0, 1.0, 9)
    kw = dict(tau1=0.05, tau2=0.01, alpha_mu1=0.4, alpha_mu2=0.7, gradient_norm=gradient_norm,
              validity=validity if weighted else None)
    c1, c2 = build_cost_volumes(views, values if mu2 else None, disp, with_mu2=mu2, **kw)
    expected = combine_costs(c1, c2, 0.3) if mu2 else c1
    g1, g2 = build_cost_volumes_batched(views, values if mu2 else None, disp, with_mu2=mu2, threads=2, **kw)
    got = combine_costs(g1, g2, 0.3) if mu2 else g1
    assert got.shape == expected.shape and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=2e-5, atol=2e-6 * float(np.abs(expected).max()))
    assert np.array_equal(got.argmin(axis=0), expected.argmin(axis=0))


def test_blocks_threads_and_window_do_not_change_the_result(rng):
    views, values, validity = _views(rng, n=3, size=24)
    disp = np.linspace(-0.8, 0.8, 7)
    base = build_cost_volumes_batched(views, values, disp, validity=validity, threads=1,
                                      plan=BatchPlan(1, 7, (0, 0), 5, 0))
    for plan, threads in ((BatchPlan(3, 2, (0, 0), 5, 0), 2), (BatchPlan(8, 7, (0, 0), 5, 0), 1)):
        other = build_cost_volumes_batched(views, values, disp, validity=validity, threads=threads, plan=plan)
        for a, b in zip(other, base):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    expected = build_cost_volumes(views, values, disp, validity=validity, window_radius=2)
    windowed = build_cost_volumes_batched(views, values, disp, validity=validity, window_radius=2)
    for a, b in zip(windowed, expected):
        np.testing.assert_allclose(a, b, rtol=2e-5, atol=1e-7)


@pytest.mark.parametrize("mu2,gradient_norm,weighted", [(True, "squared", True), (True, "squared", False),
                                                      (False, "absolute", False)])
def test_one_pair_blocks_give_the_bits_of_one_view_blocks(rng, mu2, gradient_norm, weighted):
    """The CPU's one-pair blocks (reused scratch planes, the phase ramp and spectrum product into
    reused buffers) compute what a block of all labels of a view does, bit for bit (the axis views'
    skipped gradient direction, which both take, is checked against the OpenCV reference and
    against blocks of several views above)."""
    views, values, validity = _views(rng, n=3, size=24)  # 4 of the 8 views lie on an axis (λ 0 or 1)
    disp = np.linspace(-0.8, 0.8, 7)
    kw = dict(with_mu2=mu2, gradient_norm=gradient_norm, validity=validity if weighted else None, threads=1,
              split_labels={})
    pair = build_cost_volumes_batched(views, values if mu2 else None, disp, plan=BatchPlan(1, 1, (0, 0), 5, 0), **kw)
    labels = build_cost_volumes_batched(views, values if mu2 else None, disp, plan=BatchPlan(1, 7, (0, 0), 5, 0),
                                        **kw)
    for a, b in zip(pair, labels):
        assert (a is None and b is None) or np.array_equal(a, b)


def test_same_labels_as_reference_through_the_pipeline():
    from depth.pipeline import DepthConfig, estimate
    from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield

    lf = synthesize_lightfield(SynthConfig(shape=(40, 40), n_views=5, light="diffuse", seed=5))
    cfg = dict(n_labels=9, graph_cut=False, hole_filling=False, subpixel=False)
    ref, _, _ = estimate(lf, DepthConfig(cost_backend="opencv", **cfg), track_memory=False)
    got, _, diag = estimate(lf, DepthConfig(compute="cpu", **cfg), track_memory=False)
    assert diag["cost_device"] == "cpu"
    assert np.array_equal(got, ref)


def test_device_choice():
    import torch

    assert resolve_device("cpu") == "cpu"
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ComputeError, match="compute must be one of"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ComputeError, match="install a CUDA build of torch"):
            resolve_device("cuda")


def test_memory_plan_at_lytro_size_and_refusal():
    # 9x9 views of 380², 25 labels, 5 channels (RGB, V, validity), ±1 px
    plan = plan_batches(25, 380, 380, 5, 4.0, 80, 256 * 2**20, "cpu")
    assert plan.peak_bytes <= 256 * 2**20 and plan.views_per_block * plan.labels_per_block >= 1
    assert plan.peak_bytes == batched_cost_bytes(25, 380, 380, 5, plan.padded_shape, plan.views_per_block,
                                                 plan.labels_per_block)
    gpu = plan_batches(25, 380, 380, 5, 4.0, 80, 1024**3, "cuda")
    assert gpu.views_per_block * gpu.labels_per_block > plan.views_per_block * plan.labels_per_block
    assert gpu.peak_bytes <= 1024**3
    with pytest.raises(ComputeError, match="budget"):
        plan_batches(25, 380, 380, 5, 4.0, 80, 8 * 2**20, "cpu")


def test_pipeline_estimate_at_lytro_size_is_under_one_gib():
    from depth.lightfield.model import LightField
    from depth.pipeline import DepthConfig, DepthError, _check_input, estimated_peak_bytes

    views = np.zeros((9, 9, 380, 380, 3), np.float32)
    lf = LightField(views=views, metadata={}, validity=np.ones(views.shape[:4], np.float32))
    config = DepthConfig(compute="cpu", threads=2)
    assert estimated_peak_bytes(lf, config) <= 1024**3
    with pytest.raises(DepthError, match="max_memory_bytes"):
        _check_input(lf, DepthConfig(compute="cpu", max_memory_bytes=256 * 2**20), 25)


@pytest.mark.parametrize("weighted", [False, True])
def test_batched_cubic_shift_equals_opencv(rng, weighted):
    """The batched bicubic translation is cv2.warpAffine's (interp_shift "cubic") to float32 rounding."""
    views, values, validity = _views(rng)
    disp = np.linspace(-0.213, 0.187, 9)  # shifts that are no multiple of 1/32 px
    kw = dict(tau1=0.05, tau2=0.01, validity=validity if weighted else None)
    expected = build_cost_volumes(views, values, disp, shift_method="cubic", **kw)
    got = build_cost_volumes_batched(views, values, disp, shift_method="cubic", threads=2, **kw)
    for a, b in zip(got, expected):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * float(np.abs(b).max()))
        assert np.array_equal(a.argmin(axis=0), b.argmin(axis=0))
    with pytest.raises(ValueError, match="shifts by"):
        build_cost_volumes_batched(views, values, disp, shift_method="linear")


def test_batched_sinc_shift_equals_the_plane_by_plane_path(rng):
    """The batched 8-tap Lanczos shift (OpenCV's sepFilter2D per view inside the workers)
    gives the costs of the OpenCV path's make_shifter("sinc") to float32 rounding."""
    views, values, validity = _views(rng)
    disp = np.linspace(-0.213, 0.187, 9)
    kw = dict(tau1=0.05, tau2=0.01, validity=validity)
    expected = build_cost_volumes(views, values, disp, shift_method="sinc", **kw)
    got = build_cost_volumes_batched(views, values, disp, shift_method="sinc", threads=2, **kw)
    for a, b in zip(got, expected):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * float(np.abs(b).max()))
        assert np.array_equal(a.argmin(axis=0), b.argmin(axis=0))


@pytest.mark.parametrize("shift", ["sinc", "cubic"])
def test_torch_form_of_the_separable_shifts_equals_the_opencv_form(rng, monkeypatch, shift):
    """The GPU's form of the separable shifts (torch slices and sums), run here on the CPU with
    blocks of several views and labels, gives the OpenCV form's costs to float32 rounding."""
    import depth.estimation.cost_batched as cb

    views, values, validity = _views(rng)
    disp = np.linspace(-0.213, 0.187, 9)
    kw = dict(tau1=0.05, tau2=0.01, validity=validity)
    expected = build_cost_volumes_batched(views, values, disp, shift_method=shift, threads=1, **kw)
    monkeypatch.setattr(cb, "OPENCV_SEPARABLE_ON_CPU", False)
    plan = cb.BatchPlan(3, 4, (0, 0), 5, 0)
    got = build_cost_volumes_batched(views, values, disp, shift_method=shift, threads=1, plan=plan, **kw)
    for a, b in zip(got, expected):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * float(np.abs(b).max()))


def test_the_cost_stage_restores_torch_and_opencv_thread_counts():
    import cv2
    import torch

    views = np.random.default_rng(2).uniform(0.2, 0.8, (3, 3, 24, 24, 3)).astype(np.float32)
    before = torch.get_num_threads(), cv2.getNumThreads()
    try:
        torch.set_num_threads(2)
        cv2.setNumThreads(2)
        build_cost_volumes_batched(views, None, np.linspace(-0.5, 0.5, 3), with_mu2=False, threads=2)
        assert (torch.get_num_threads(), cv2.getNumThreads()) == (2, 2)
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


def test_the_luminance_cost_is_c_mu1_on_the_grey_image(rng):
    """Grey views (R = G = B): Eq. 7's RGB SAD is 3 |Δ grey|, so the luminance C_μ1 equals C_μ1;
    coloured views: they differ (and C_μ1 and C_μ2 are the same with or without it)."""
    views, values, validity = _views(rng)
    disps = np.linspace(-0.2, 0.8, 6)
    grey = np.repeat(views.mean(axis=-1, keepdims=True), 3, axis=-1).astype(np.float32)
    kwargs = dict(tau1=0.05, tau2=0.01, validity=validity, threads=1)
    lum: dict = {}
    c1, c2 = build_cost_volumes_batched(grey, values, disps, luminance=lum, **kwargs)
    np.testing.assert_allclose(lum["c_mu1"], c1, rtol=1e-5, atol=1e-7)
    lum = {}
    c1_colour, c2_colour = build_cost_volumes_batched(views, values, disps, luminance=lum, **kwargs)
    plain1, plain2 = build_cost_volumes_batched(views, values, disps, **kwargs)
    np.testing.assert_array_equal(c1_colour, plain1)
    np.testing.assert_array_equal(c2_colour, plain2)
    assert np.abs(lum["c_mu1"] - c1_colour).max() > 1e-3


@pytest.mark.parametrize("plan", [BatchPlan(1, 1, (0, 0), 5, 0), BatchPlan(3, 2, (0, 0), 5, 0),
                                  BatchPlan(8, 7, (0, 0), 5, 0)])
def test_the_luminance_cost_is_the_same_in_every_block_plan_with_split_halves(rng, plan):
    views, values, validity = _views(rng)
    grey = np.repeat(views.mean(axis=-1, keepdims=True), 3, axis=-1).astype(np.float32)
    disps = np.linspace(-0.2, 0.8, 7)
    offsets = [(a, b) for a in range(-2, 3) for b in range(-2, 3) if (a, b) != (0, 0)]
    view_weights = {o: 0.5 + 0.1 * (i % 5) for i, o in enumerate(offsets)}
    lum, split = {}, {}
    c1, _ = build_cost_volumes_batched(grey, values, disps, tau1=0.05, tau2=0.01, validity=validity,
                                       view_weights=view_weights, split_labels=split, plan=plan, luminance=lum,
                                       threads=2)
    np.testing.assert_allclose(lum["c_mu1"], c1, rtol=1e-5, atol=1e-7)
    assert set(split) == {"a", "b"}
