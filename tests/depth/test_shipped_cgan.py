"""The bundled generator (assets/cgan) and its model card: version-2 weights that keep sub-pixel
shifts and gain over the input on pairs of the held-out renderer (a small fixed batch, so the test
stays fast; the full numbers are in assets/docs/reports/table1.md)."""

import json

import numpy as np
import pytest

from assets import asset_path
from depth.illumination.cgan import FILE_VERSION, GeneratorConfig, default_weights_path, load_generator
from depth.illumination.image_metrics import batch_metrics
from depth.illumination.normalise import normalise_views
from depth.illumination.shift_transfer import shift_transfer
from depth.synthetic.skin_images import make_pairs, split_seeds, stack_pairs


def test_bundled_weights_load_and_have_a_model_card():
    path = default_weights_path()
    assert path.stat().st_size < 5 * 1024**2
    g = load_generator(path)
    assert isinstance(g.config, GeneratorConfig) and FILE_VERSION == 3
    card = json.loads(asset_path("cgan", "model_card.json").read_text())
    for key in ("generator_config", "data", "losses", "steps_done", "train_time_s", "final_losses", "best_validation",
                "test"):
        assert key in card
    assert card["generator_config"] == {k: getattr(g.config, k) for k in card["generator_config"]}
    assert card["losses"]["equivariance"] > 0 and card["losses"]["warp_consistency"] > 0
    held = card["test"]["heldout_renderer"]
    assert {"fitted_psnr", "detail_ssim", "transfer_0.2-0.3", "transfer_0.3-0.45"} <= set(held)


@pytest.fixture(scope="module")
def heldout():
    # 4 test pairs of the held-out renderer (one per lighting condition), a size not trained on.
    return stack_pairs(make_pairs(split_seeds("test", 4), (80, 80), variant="heldout"))


def test_shipped_cgan_and_fusion_keep_a_half_pixel_shift_in_the_fine_bands(heldout):
    for method in ("cgan", "fusion"):
        st = shift_transfer(lambda v: normalise_views(v, method), heldout[0][:2])
        assert st["0.2-0.3"] >= 0.9 and st["0.3-0.45"] >= 0.9, (method, st)


def test_shipped_cgan_gains_over_the_input_on_the_held_out_renderer(heldout):
    inputs, refs = heldout
    base = batch_metrics(inputs, refs)
    ours = batch_metrics(normalise_views(inputs, "cgan"), refs)
    assert np.mean(ours["psnr"]) > np.mean(base["psnr"]) + 5.0  # exposure and shading
    assert np.mean(ours["fitted_psnr"]) > np.mean(base["fitted_psnr"]) + GAIN_FITTED_DB


#: Exposure-fitted PSNR gain the test demands on its 4 pairs (about half of what was measured on them).
GAIN_FITTED_DB = 0.1
