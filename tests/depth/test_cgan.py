"""pix2pix generator/discriminator (shift-equivariant U-Net), its losses, training, checkpoints and the
weights file format."""

import pickle

import numpy as np
import pytest
import torch

from depth.illumination.cgan import (CGANWeightsError, GeneratorConfig, PatchDiscriminator, UNetGenerator, init_weights,
                        load_generator, run_generator, save_generator)
from depth.illumination.cgan_train import small_config, train_cgan
from depth.synthetic.skin_images import make_pairs, split_seeds, stack_neighbours, stack_pairs

TINY = GeneratorConfig(base_width=4, max_width=8, depth=3)


@pytest.fixture(scope="module")
def tiny_data():
    train = make_pairs(split_seeds("train", 8), (48, 48), with_neighbour=True)
    return {"train": stack_pairs(train), "train_nb": stack_neighbours(train),
            "val": stack_pairs(make_pairs(split_seeds("val", 4), (48, 48)))}


def _tiny_model(seed=0):
    torch.manual_seed(seed)
    g = UNetGenerator(TINY)
    init_weights(g)
    return g.eval()


def test_patchgan_has_a_70px_receptive_field():
    d = PatchDiscriminator().eval()  # eval: batch norm must not couple all pixels
    x = torch.zeros(1, 3, 128, 128, requires_grad=True)
    out = d(x, torch.zeros(1, 3, 128, 128))
    out[0, 0, out.shape[2] // 2, out.shape[3] // 2].backward()
    rows = torch.nonzero(x.grad[0].abs().sum(0).sum(1)).ravel()
    assert int(rows.max() - rows.min() + 1) == 70


def test_inference_any_size_batch_independent_and_threads_kept(rng):
    g = _tiny_model()
    views = rng.uniform(0, 1, (3, 37, 53, 3)).astype(np.float32)
    torch.set_num_threads(1)
    out = run_generator(g, views, batch_size=2)
    assert torch.get_num_threads() == 1
    assert out.shape == views.shape and 0 <= out.min() and out.max() <= 1
    one = run_generator(g, views[1:2], batch_size=1)
    assert np.allclose(out[1], one[0], atol=1e-6)  # eval mode: a view's output ignores its batch
    assert np.array_equal(run_generator(g, views), run_generator(g, views))


def test_tiny_cgan_trains_its_loss_drops_and_is_deterministic(tmp_path, tiny_data):
    cfg = small_config(out_dir=str(tmp_path / "a"), steps=30, val_every=10, checkpoint_every=10,
                       generator=TINY, patience=100)
    res = train_cgan(cfg, data=tiny_data)
    l1 = [h["loss_l1"] for h in res.history]
    assert l1[-1] < l1[0]
    assert res.weights_path.is_file() and res.card_path.is_file()
    g1 = load_generator(res.weights_path, expected=TINY)
    res2 = train_cgan(small_config(out_dir=str(tmp_path / "b"), steps=30, val_every=10, checkpoint_every=10,
                                   generator=TINY, patience=100), data=tiny_data)
    g2 = load_generator(res2.weights_path)
    for (k, a), b in zip(g1.state_dict().items(), g2.state_dict().values()):
        assert torch.equal(a, b), k


def test_resume_after_an_interruption_continues_bit_for_bit(tmp_path, tiny_data):
    def cfg(out, resume=False):
        return small_config(out_dir=str(out), steps=10, val_every=5, checkpoint_every=5, generator=TINY,
                            patience=100, resume=resume)

    full = train_cgan(cfg(tmp_path / "full"), data=tiny_data)

    def interrupt(line):  # Ctrl-C right after the first validation
        if line.startswith("{"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_cgan(cfg(tmp_path / "part"), data=tiny_data, log=interrupt)
    assert (tmp_path / "part" / "checkpoint.pt").is_file()
    resumed = train_cgan(cfg(tmp_path / "part", resume=True), data=tiny_data)
    assert resumed.steps_done == 10
    assert [h["loss_l1"] for h in resumed.history] == [h["loss_l1"] for h in full.history]
    a, b = load_generator(full.weights_path), load_generator(resumed.weights_path)
    for x, y in zip(a.state_dict().values(), b.state_dict().values()):
        assert torch.equal(x, y)


def test_a_sigterm_stops_training_after_a_whole_step_and_names_itself(tmp_path, tiny_data):
    """SIGTERM (and SIGHUP) finish the step, save the checkpoint and raise a KeyboardInterrupt that
    carries the signal, so `palpate train-cgan` exits 143 (not Ctrl-C's 130)."""
    import os
    import signal

    from depth.illumination.cgan_train import TrainingStopped
    from palpation.stop_signals import exit_status

    def terminate(line):  # a SIGTERM right after the first validation, mid-run
        if line.startswith("{"):
            os.kill(os.getpid(), signal.SIGTERM)

    config = small_config(out_dir=str(tmp_path), steps=10, val_every=5, checkpoint_every=100, generator=TINY,
                          patience=100)
    with pytest.raises(TrainingStopped) as err:
        train_cgan(config, data=tiny_data, log=terminate)
    assert exit_status(err.value) == 143
    assert (tmp_path / "checkpoint.pt").is_file()
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the training's handler is gone


def test_early_stopping_stops(tmp_path, tiny_data):
    res = train_cgan(small_config(out_dir=str(tmp_path), steps=200, val_every=2, checkpoint_every=50,
                                  generator=TINY, patience=1, min_delta_db=100.0), data=tiny_data)
    assert res.stopped_early and res.steps_done == 4


def test_weights_round_trip_and_bad_files_get_clear_errors(tmp_path):
    g = _tiny_model()
    path = tmp_path / "g.pt"
    save_generator(g, path, half=False)
    g2 = load_generator(path)
    for a, b in zip(g.state_dict().values(), g2.state_dict().values()):
        assert torch.equal(a, b)
    with pytest.raises(CGANWeightsError, match="differs from the expected"):
        load_generator(path, expected=GeneratorConfig())
    torch.save(g, tmp_path / "module.pt")  # a pickled nn.Module, not a state_dict
    with pytest.raises(CGANWeightsError, match="pickled"):
        load_generator(tmp_path / "module.pt")
    torch.save(PatchDiscriminator().state_dict(), tmp_path / "other.pt")  # another network's weights
    with pytest.raises(CGANWeightsError, match="not a generator"):
        load_generator(tmp_path / "other.pt")
    payload = torch.load(path, weights_only=True)
    payload["config"]["base_width"] = 8  # architecture header that does not fit the tensors
    torch.save(payload, tmp_path / "mismatch.pt")
    with pytest.raises(CGANWeightsError, match="do not fit"):
        load_generator(tmp_path / "mismatch.pt")
    (tmp_path / "junk.pt").write_bytes(pickle.dumps({"a": 1}) + b"junk")
    with pytest.raises(CGANWeightsError):
        load_generator(tmp_path / "junk.pt")
    with pytest.raises(CGANWeightsError, match="not found"):
        load_generator(tmp_path / "missing.pt")


def test_bad_views_are_rejected():
    g = _tiny_model()
    with pytest.raises(ValueError, match="shape"):
        run_generator(g, np.zeros((1, 8, 8, 4), np.float32))
    bad = np.zeros((1, 8, 8, 3), np.float32)
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        run_generator(g, bad)


def test_dataset_cache_is_reused_exactly(tmp_path):
    from depth.illumination.cgan_train import _cached_dataset

    cfg = small_config(out_dir=str(tmp_path), n_train=2, n_val=1, n_test=0)
    first = _cached_dataset(cfg, tmp_path)
    assert (tmp_path / "dataset.npz").is_file()
    second = _cached_dataset(cfg, tmp_path)
    for split in first:
        assert np.array_equal(first[split][0], second[split][0])
        assert np.array_equal(first[split][1], second[split][1])


def test_old_architecture_weights_get_a_one_line_error_naming_the_version(tmp_path):
    g = _tiny_model()
    save_generator(g, tmp_path / "g.pt")
    payload = torch.load(tmp_path / "g.pt", weights_only=True)
    payload["version"] = 1  # a file of the pix2pix U-Net (stride-2 / transposed convolutions)
    torch.save(payload, tmp_path / "v1.pt")
    with pytest.raises(CGANWeightsError, match="version 1") as info:
        load_generator(tmp_path / "v1.pt")
    assert "\n" not in str(info.value) and "train-cgan" in str(info.value)


def test_generator_passes_sub_pixel_shifts_where_a_strided_pix2pix_net_does_not(rng):
    """The measurement of issue 11 at initialisation: blur-pool + binomial up-sampling keep the fine
    band's shift, stride-2 convolutions + transposed convolutions lose it."""
    from torch import nn

    from depth.illumination.shift_transfer import shift_transfer

    views = stack_pairs(make_pairs(split_seeds("val", 2), (64, 64)))[0]
    torch.manual_seed(0)
    g = UNetGenerator(GeneratorConfig(base_width=8, max_width=16, depth=3))  # PyTorch's default init
    ours = shift_transfer(lambda v: run_generator(g.eval(), v), views)
    torch.manual_seed(0)
    strided = nn.Sequential(nn.Conv2d(3, 16, 4, 2, 1), nn.LeakyReLU(0.2), nn.ConvTranspose2d(16, 3, 4, 2, 1)).eval()

    def run_strided(v):
        with torch.no_grad():
            return strided(torch.from_numpy(v).permute(0, 3, 1, 2)).permute(0, 2, 3, 1).numpy()

    theirs = shift_transfer(run_strided, views)
    assert abs(ours["0.2-0.3"] - 1) < 0.12 and abs(ours["0.3-0.45"] - 1) < 0.12, ours
    assert abs(theirs["0.2-0.3"]) < 0.5 and abs(theirs["0.3-0.45"]) < 0.5, theirs


def test_fourier_shift_warp_and_equivariance_loss(rng):
    from depth.illumination.cgan_train import equivariance_loss, torch_fourier_shift, warp_by_flow
    from scipy import ndimage

    img = ndimage.gaussian_filter(rng.uniform(0, 1, (40, 40, 3)), (1.5, 1.5, 0))  # band-limited
    x = torch.from_numpy(img).permute(2, 0, 1)[None]
    # An integer shift is a roll in the interior; a sub-pixel one agrees with the numpy shift there.
    rolled = torch_fourier_shift(x, torch.tensor([0.0], dtype=x.dtype), torch.tensor([2.0], dtype=x.dtype))
    assert torch.allclose(rolled[..., 4:-4, 6:-4], x[..., 4:-4, 4:-6], atol=5e-3)
    smooth = np.stack([np.outer(np.sin(np.arange(40) * 0.3 + c), np.cos(np.arange(40) * 0.2)) for c in range(3)], -1)
    shifted = torch_fourier_shift(torch.from_numpy(smooth).permute(2, 0, 1)[None],
                                  torch.tensor([0.3], dtype=x.dtype), torch.tensor([-0.4], dtype=x.dtype))
    yy, xx = np.arange(40.0)[:, None] - 0.3, np.arange(40.0)[None, :] + 0.4
    exact = np.stack([np.sin(yy * 0.3 + c) * np.cos(xx * 0.2) for c in range(3)], -1)
    assert np.abs(shifted[0].permute(1, 2, 0).numpy() - exact)[8:-8, 8:-8].max() < 0.025  # amplitude 1
    # Warping by a constant integer flow samples x(q + flow).
    flow = torch.zeros(1, 2, 40, 40, dtype=x.dtype)
    flow[:, 1] = 3.0
    assert torch.allclose(warp_by_flow(x, flow)[..., :, :-3], x[..., :, 3:], atol=1e-9)
    # A network that commutes with shifts (identity) has no equivariance loss; a grid-locked one has.
    dy, dx = torch.tensor([0.3], dtype=x.dtype), torch.tensor([0.5], dtype=x.dtype)
    sx = torch_fourier_shift(x, dy, dx)
    assert float(equivariance_loss(sx, x, dy, dx)) < 1e-9
    assert float(equivariance_loss(x, x, dy, dx)) > 1e-3


def test_gain_head_starts_as_the_input_and_keeps_its_texture(rng):
    """The default head predicts a smooth gain / tone-exponent field applied to the input: at the
    pix2pix initialisation it passes the input; with any weights the output's fine detail is the
    input's, scaled (a perturbed head changes brightness, not texture)."""
    from scipy import ndimage

    views = stack_pairs(make_pairs(split_seeds("val", 2), (48, 48)))[0]
    g = _tiny_model()
    assert g.config.output == "gain"
    start = run_generator(g, views)  # the exposure-normalised input
    assert np.abs(start / start.mean(axis=(1, 2, 3), keepdims=True) - views / views.mean(axis=(1, 2, 3), keepdims=True)).max() < 0.02
    with torch.no_grad():
        g.head.bias.copy_(torch.tensor([0.03, -0.03, 0.02, -0.04, 0.01, 0.03]))  # x10: gains 0.7-1.3, exponents 0.7-1.3
        g.head.weight.normal_(0.0, 0.01, generator=torch.Generator().manual_seed(1))
    out = run_generator(g, views).astype(np.float64)
    detail = lambda a: a - ndimage.gaussian_filter(a, (0, 2, 2, 0))  # noqa: E731
    corr = np.corrcoef(detail(out)[:, 4:-4, 4:-4].ravel(), detail(views.astype(np.float64))[:, 4:-4, 4:-4].ravel())[0, 1]
    assert np.abs(out - start).mean() > 0.03 and corr > 0.9, corr
    image_head = UNetGenerator(GeneratorConfig(base_width=4, max_width=8, depth=3, output="image"))
    assert image_head.head.out_channels == 3 and g.head.out_channels == 6
    with pytest.raises(ValueError, match="output"):
        GeneratorConfig(output="shading")


def test_version_2_files_load_as_the_image_head_and_version_1_is_refused(tmp_path):
    g = UNetGenerator(GeneratorConfig(base_width=4, max_width=8, depth=3, output="image"))
    init_weights(g)
    save_generator(g, tmp_path / "g.pt")
    payload = torch.load(tmp_path / "g.pt", weights_only=True)
    payload["version"] = 2  # version 2 had no output / gain_smoothing fields: the image head
    payload["config"] = {k: v for k, v in payload["config"].items() if k not in ("output", "gain_smoothing")}
    torch.save(payload, tmp_path / "v2.pt")
    loaded = load_generator(tmp_path / "v2.pt")
    assert loaded.config.output == "image"
    x = np.random.default_rng(0).uniform(0, 1, (1, 32, 32, 3)).astype(np.float32)
    assert np.allclose(run_generator(loaded, x), run_generator(g.eval(), x), atol=2e-3)  # float16 storage
