"""normalise 'cgan_shared': the centre view's CGAN correction applied to every view (issue 11)."""

import numpy as np
import pytest
import torch

from depth.illumination import cgan
from depth.illumination.cgan import CGANWeightsError, GeneratorConfig, UNetGenerator, apply_gain_fields, save_generator
from depth.illumination.normalise import normalise_lightfield, normalise_lightfield_with_centre_pass, normalise_views
from depth.illumination.shared_correction import apply_shared_correction, centre_correction, cgan_shared_views
from depth.illumination.shift_transfer import fourier_shift
from depth.lightfield.model import LightField


def _texture(rng, size=40):
    from scipy import ndimage

    grey = ndimage.gaussian_filter(rng.standard_normal((size, size)), 0.8, mode="wrap")
    grey = 0.45 + 0.12 * grey / grey.std()
    return np.clip(np.stack([grey, 0.9 * grey, 0.8 * grey], -1), 0.05, 0.95).astype(np.float32)


def _constant_fields(size, log_gain, log_exponent=0.0, scale=1.0, output=None):
    shape = (size, size, 3)
    return {"log_gain": np.full(shape, log_gain, np.float32), "log_exponent": np.full(shape, log_exponent, np.float32),
            "scale": scale, "output": output}


def test_a_constant_field_gives_each_view_back_scaled_and_keeps_a_subpixel_shift_exactly(rng):
    view = _texture(rng)
    shifted = np.clip(fourier_shift(view, 0.37), 0, 1).astype(np.float32)  # circular: no border loss
    views = np.stack([view, shifted])
    out = apply_shared_correction(views, _constant_fields(40, -0.3), view, "gain")  # a constant field: any sigma_px
    np.testing.assert_allclose(out, np.exp(-0.3) * views, rtol=1e-6, atol=1e-7)
    # the correction is the same for both views: the shift between them survives to float tolerance
    np.testing.assert_allclose(fourier_shift(out[0], 0.37), out[1], atol=1e-5)
    # a gain above 1 is brought down to 1 (a global factor): nothing is clipped that was not
    np.testing.assert_allclose(apply_shared_correction(views, _constant_fields(40, 0.7), view, "gain"), views, atol=1e-7)
    # "ratio": the generator's brightness ratio on the centre view, here 0.5 everywhere
    ratio = apply_shared_correction(views, _constant_fields(40, 0.0, output=0.5 * view), view, "ratio", sigma_px=3.0)
    np.testing.assert_allclose(ratio, 0.5 * views, rtol=1e-2)  # (x/2 + eps) / (x + eps) ~ 0.5, low-passed
    tone = apply_shared_correction(views, _constant_fields(40, -0.2, 0.0, scale=1.2), view, "tone")
    np.testing.assert_allclose(tone, np.exp(-0.2) * (1.2 * views + 1e-3) - 1e-3, rtol=1e-5, atol=1e-6)


def test_a_smooth_field_moves_with_the_views_and_a_rough_one_would_not(rng):
    """Where the field varies, each view is multiplied by the centre view's field at the same
    pixel: view k is the field times view k - a per-view correction (like normalise 'cgan') is not."""
    view = _texture(rng)
    yy, xx = np.mgrid[0:40, 0:40]
    field = _constant_fields(40, 0.0)
    field["log_gain"] = np.repeat((-0.5 + 0.4 * np.sin(xx / 9.0) * np.cos(yy / 11.0))[..., None], 3, -1)
    views = np.stack([view, np.clip(fourier_shift(view, 0.5), 0, 1).astype(np.float32)])
    out = apply_shared_correction(views, field, view, "gain", sigma_px=0.0)
    g = np.exp(field["log_gain"] - max(0.0, field["log_gain"].max()))
    np.testing.assert_allclose(out, g * views, rtol=1e-5, atol=1e-7)
    rough = apply_shared_correction(views, field, view, "gain", sigma_px=0.0)
    smooth = apply_shared_correction(views, field, view, "gain", sigma_px=4.0)
    assert not np.allclose(rough, smooth)  # sigma_px low-passes the field


def test_bundled_generator_centre_output_matches_cgan_and_the_guide_reuses_its_pass(rng, monkeypatch):
    torch.set_num_threads(1)
    views = rng.uniform(0.2, 0.8, (3, 3, 32, 36, 3)).astype(np.float32)
    lf = LightField(views=views)
    per_view = cgan.run_generator(cgan.cached_generator(), lf.centre_view[None])[0]
    out, centre_pass = normalise_lightfield_with_centre_pass(lf, "cgan_shared", correction="tone", sigma_px=0.0)
    np.testing.assert_array_equal(out.views, normalise_lightfield(lf, "cgan_shared", correction="tone", sigma_px=0.0).views)
    np.testing.assert_allclose(out.centre_view, per_view, atol=1e-5)  # the centre view gets the generator's output
    fields = centre_correction(lf.centre_view)
    np.testing.assert_allclose(out.views[0, 2], apply_shared_correction(views[0, 2][None], fields, lf.centre_view,
                                                                        "tone", sigma_px=0.0)[0], atol=1e-6)
    assert not np.allclose(out.views[0, 2], cgan.run_generator(cgan.cached_generator(), views[0, 2][None])[0], atol=1e-3)
    assert centre_pass.model is cgan.cached_generator()
    np.testing.assert_array_equal(centre_pass.view, lf.centre_view)
    assert normalise_lightfield_with_centre_pass(lf, "tan-triggs")[1] is None  # no generator pass to hand on

    def no_run(*args, **kwargs):
        raise AssertionError("the generator ran again on the centre view")

    monkeypatch.setattr(cgan, "run_generator", no_run)
    guide = normalise_views(lf.centre_view[None], "cgan", centre_pass=centre_pass)[0]  # the pipeline's guide stage
    np.testing.assert_array_equal(guide, per_view)
    guide[:] = 0.0  # the caller's copy: the pass keeps its output
    np.testing.assert_array_equal(normalise_views(lf.centre_view[None], "cgan", centre_pass=centre_pass)[0], per_view)


def _counted_generator_views(monkeypatch) -> dict[str, int]:
    """Counts the views every generator pass sees (its shared trunk, used by ``forward`` and ``fields``)."""
    seen = {"views": 0}
    features = UNetGenerator._features

    def counted(self, x):
        seen["views"] += int(x.shape[0])
        return features(self, x)

    monkeypatch.setattr(UNetGenerator, "_features", counted)
    return seen


def test_a_centre_pass_serves_only_its_own_view_and_generator_and_nothing_is_kept_between_calls(rng, monkeypatch,
                                                                                              tmp_path):
    torch.set_num_threads(1)
    view = rng.uniform(0.2, 0.8, (1, 24, 28, 3)).astype(np.float32)
    out, centre_pass = cgan_shared_views(view, centre=0, return_centre_pass=True)
    seen = _counted_generator_views(monkeypatch)
    expected = cgan.run_generator(cgan.cached_generator(), view)[0]
    assert seen["views"] == 1
    np.testing.assert_array_equal(normalise_views(view, "cgan", centre_pass=centre_pass)[0], expected)
    assert seen["views"] == 1  # its own view and generator: reused
    other = view.copy()
    other[0, 3, 4, 1] = np.nextafter(other[0, 3, 4, 1], np.float32(1))  # one bit of one sample differs
    normalise_views(other, "cgan", centre_pass=centre_pass)
    assert seen["views"] == 2
    copy = tmp_path / "copy.pt"
    copy.write_bytes(cgan.default_weights_path().read_bytes())  # another file: another generator object
    normalise_views(view, "cgan", centre_pass=centre_pass, weights=copy)
    assert seen["views"] == 3
    normalise_views(view, "cgan")
    normalise_views(view, "cgan")  # no store: a pass is only what the caller hands on
    assert seen["views"] == 5


def test_the_pipeline_chain_runs_the_generator_once_with_the_bits_of_two_runs(monkeypatch):
    """normalise="cgan_shared" hands the centre view's pass to guide="cgan": one generator pass, and
    the same disparity as a chain whose guide runs the generator itself."""
    from depth import pipeline
    from depth.pipeline import DepthConfig, estimate
    from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield

    torch.set_num_threads(1)
    lf = synthesize_lightfield(SynthConfig(shape=(40, 40), n_views=5, seed=3))
    seen = _counted_generator_views(monkeypatch)
    chain = DepthConfig(normalise="cgan_shared", guide="cgan")
    shared, _, _ = estimate(lf, chain, track_memory=False)
    assert seen["views"] == 1
    fusion_guide, _, _ = estimate(lf, DepthConfig(normalise="cgan_shared", guide="fusion"), track_memory=False)
    assert seen["views"] == 2  # the fusion guide's CGAN part reuses the pass too
    monkeypatch.setattr(pipeline, "PASS_METHODS", ())  # the guide does not get the pass
    alone, _, _ = estimate(lf, chain, track_memory=False)
    assert seen["views"] == 4
    np.testing.assert_array_equal(shared, alone)
    dark = LightField(views=(lf.views * 0.3).astype(np.float32), metadata=lf.metadata)
    monkeypatch.setattr(pipeline, "PASS_METHODS", ("cgan", "fusion"))
    estimate(dark, chain, track_memory=False)  # auto exposure: the guide's centre view is not the one normalised
    assert seen["views"] == 6


def test_fields_reproduce_forward_and_bad_options_get_clear_errors(rng, tmp_path):
    torch.manual_seed(0)
    g = UNetGenerator(GeneratorConfig(base_width=4, max_width=8, depth=3)).eval()
    torch.nn.init.normal_(g.head.weight, 0.0, 0.05)  # non-zero fields
    x = torch.from_numpy(rng.uniform(-1, 1, (2, 3, 24, 20)).astype(np.float32))
    with torch.no_grad():
        a, b = g.fields(x)
        assert a.shape == x.shape and float(a.abs().max()) > 1e-3
        assert torch.equal(g(x), apply_gain_fields(x, a, b))
    image = UNetGenerator(GeneratorConfig(base_width=4, max_width=8, depth=3, output="image"))
    with pytest.raises(ValueError, match="gain head"):
        image.fields(x)
    path = tmp_path / "image_head.pt"
    save_generator(image, path)
    views = rng.uniform(0.2, 0.8, (3, 16, 16, 3)).astype(np.float32)
    with pytest.raises(CGANWeightsError, match="gain-field generator"):
        cgan_shared_views(views, weights=path)
    with pytest.raises(ValueError, match="correction"):
        cgan_shared_views(views, correction="magic")
    with pytest.raises(ValueError, match="centre"):
        cgan_shared_views(views, centre=3)


def test_clipped_and_black_samples_keep_their_level(rng):
    """The matching finds clipped and black samples by their level: the correction moves neither
    and makes no sample black that was not."""
    view = _texture(rng, 24)
    view[:4] = 1.0  # clipped rows
    view[-4:] = 0.005  # black rows
    view[10:12] = 0.015  # dim, not black: a gain of exp(-1) would make them black
    out = apply_shared_correction(view[None], _constant_fields(24, -1.0), view, "gain", sigma_px=0.0)[0]
    np.testing.assert_array_equal(out[:4], view[:4])
    np.testing.assert_array_equal(out[-4:], view[-4:])
    assert out[10:12].max(-1).min() > 0.01 and np.allclose(out[5:9], np.exp(-1.0) * view[5:9], rtol=1e-6)
    plain = apply_shared_correction(view[None], _constant_fields(24, -1.0), view, "gain", 0.0, keep_levels=False)[0]
    assert plain[:4].max() < 0.5  # without it the clipped rows would be dimmed


@pytest.fixture
def torch_thread_count():
    """Restores torch's (process-wide) thread count after a test that changes it."""
    previous = torch.get_num_threads()
    yield
    torch.set_num_threads(previous)


def test_single_view_generator_pass_gives_the_same_bits_at_any_torch_thread_count(rng, torch_thread_count):
    """The depth pipeline's guide runs the generator on the centre view: its bits must not depend on
    the machine's cores (torch's convolutions round differently with other thread counts)."""
    view = rng.uniform(0.2, 0.8, (1, 40, 44, 3)).astype(np.float32)
    outs = []
    for threads in (2, 1):
        torch.set_num_threads(threads)
        outs.append(normalise_views(view, "cgan")[0])
        assert torch.get_num_threads() == threads  # restored after the pass
    np.testing.assert_array_equal(outs[0], outs[1])
