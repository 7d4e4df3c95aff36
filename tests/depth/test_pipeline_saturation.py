"""The share of clipped samples (a pass over the whole light field) is measured only where a rule uses it,
and at most one such pass is made: the saturated-sample weights' pass gives the share with it."""

import numpy as np
import pytest

from depth import pipeline
from depth.estimation import photometric
from depth.estimation.photometric import SATURATION_LEVEL
from depth.lightfield.model import LightField
from depth.pipeline import DepthConfig, estimate
from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield


@pytest.fixture(scope="module")
def lightfields():
    lf = synthesize_lightfield(SynthConfig(shape=(40, 40), n_views=5, seed=3))
    bright = LightField(views=np.clip(lf.views * 1.6, 0, 1).astype(np.float32), metadata=lf.metadata)
    return lf, bright


def _count_passes(monkeypatch) -> dict[str, int]:
    """Counts channel_max over a whole light field (U, V, H, W, C), in the pipeline and in the
    saturated-sample weights: the passes that can give the saturated share."""
    seen = {"passes": 0}
    real = pipeline.channel_max

    def spy(views):
        seen["passes"] += int(np.ndim(views) == 5)
        return real(views)

    monkeypatch.setattr(pipeline, "channel_max", spy)
    monkeypatch.setattr(photometric, "channel_max", spy)
    return seen


@pytest.mark.parametrize("options", [
    {"zncc_weight": 0.0},  # no ZNCC term: the refinement uses the matched volume
    {},  # views below zncc_min_size_px: no ZNCC term either
    {"zncc_min_size_px": 0, "subpixel_zncc_weight": 0.85},  # the cut's own share
    {"zncc_min_size_px": 0, "subpixel": False},  # no refinement
])
def test_the_pass_is_not_made_where_no_rule_needs_it(lightfields, monkeypatch, options):
    lf, _ = lightfields
    seen = _count_passes(monkeypatch)
    _, _, diag = estimate(lf, DepthConfig(shift_method="phase", exclude_bad_views=False, **options),
                          track_memory=False)
    assert seen["passes"] == 0  # no sample weights, no rule: no pass
    assert "saturated_share" not in diag
    estimate(lf, DepthConfig(shift_method="phase", **options), track_memory=False)
    assert seen["passes"] == 1  # the bad-view check's weights: one pass, and no second for the share


@pytest.mark.parametrize("shift_method", ["phase", "auto"])
def test_the_pass_is_made_once_where_the_detail_share_or_the_auto_shift_needs_it(lightfields, monkeypatch,
                                                                                 shift_method):
    lf, bright = lightfields
    seen = _count_passes(monkeypatch)
    config = DepthConfig(shift_method=shift_method, zncc_min_size_px=0)
    _, _, diag = estimate(bright, config, track_memory=False)
    assert seen["passes"] == 1  # the weights, "auto" and the detail share all ask: measured once
    share = float(np.mean(bright.views.max(axis=-1) >= SATURATION_LEVEL))
    assert diag["saturated_share"] == share > config.subpixel_max_saturated_share
    assert diag["subpixel_zncc_weight"] == config.zncc_weight  # clipped views: the matched volume
    _, _, diag = estimate(lf, config, track_memory=False)
    assert seen["passes"] == 2 and diag["saturated_share"] == 0.0
    assert diag["subpixel_zncc_weight"] == config.subpixel_zncc_weight
