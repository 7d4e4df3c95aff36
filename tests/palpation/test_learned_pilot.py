"""The learned pilot of the local Wiener filter: the option, its weights, what it keeps, its bits."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from palpation.learned_pilot import learned_pilot, load_pilot, pilot_weights_path
from palpation.local_wiener import denoise_local, threshold_pilot

ROOT = Path(__file__).resolve().parents[2]


def _furrows(size: int = 64, spacing_cells: float = 7.0) -> np.ndarray:
    """A crossed mesh of 40 µm furrows (metres), not the generator's skin."""
    y, x = np.mgrid[0:size, 0:size].astype(float)
    d1 = np.abs(((x + 0.3 * y) / spacing_cells) % 1.0 - 0.5) * spacing_cells
    d2 = np.abs(((y - 0.2 * x) / (1.3 * spacing_cells)) % 1.0 - 0.5) * 1.3 * spacing_cells
    return -40e-6 * np.maximum(np.exp(-(d1 / 1.2) ** 2), np.exp(-(d2 / 1.2) ** 2))


def _correlated(shape, level_m: float, seed: int) -> np.ndarray:
    n = gaussian_filter(np.random.default_rng(seed).standard_normal(shape), 1.5, mode="wrap")
    return n * (level_m / n.std())


def test_the_shipped_weights_load_and_a_missing_or_foreign_file_is_a_one_line_error(tmp_path):
    from palpation.pilot_net import PilotWeightsError

    assert pilot_weights_path().is_file()
    net = load_pilot()
    assert sum(p.numel() for p in net.parameters()) < 200_000  # a small network, a small file
    with pytest.raises(PilotWeightsError, match="not found") as missing:
        load_pilot(tmp_path / "absent.pt")
    assert "\n" not in str(missing.value) and "absent.pt" in str(missing.value)
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(PilotWeightsError, match="junk.pt"):
        load_pilot(tmp_path / "junk.pt")
    import torch

    torch.save({"weight": torch.zeros(2)}, tmp_path / "other.pt")  # a state_dict of something else
    with pytest.raises(PilotWeightsError, match="header"):
        load_pilot(tmp_path / "other.pt")


def test_the_pilot_option_is_checked_and_the_learned_one_is_used():
    from palpation.surface import SurfaceParams

    clean = _furrows()
    noisy = clean + _correlated(clean.shape, 10e-6, 3)
    with pytest.raises(ValueError, match="pilot"):
        denoise_local(noisy, 10e-6, 1.5, 24, pilot="oracle")
    with pytest.raises(ValueError, match="SurfaceParams.pilot"):
        SurfaceParams(pilot="magic")
    threshold = denoise_local(noisy, 10e-6, 1.5, 24, pilot="threshold")
    assert np.array_equal(threshold, denoise_local(noisy, 10e-6, 1.5, 24))  # the former default, same bits
    learned = denoise_local(noisy, 10e-6, 1.5, 24, pilot="learned")
    assert np.array_equal(learned, denoise_local(noisy, 10e-6, 1.5, 24, pilot=learned_pilot(noisy, 10e-6, 1.5, 24)))
    assert not np.allclose(learned, threshold, atol=0.1e-6)


def test_the_learned_pilot_reaches_the_surface_through_its_params():
    from palpation.surface import SurfaceParams, denoised_heights

    clean = _furrows()
    noisy = clean + _correlated(clean.shape, 10e-6, 4)
    spacing = (80e-6, 80e-6)
    by_params = denoised_heights(noisy, SurfaceParams(pilot="learned"), None, spacing)
    assert not np.allclose(by_params, denoised_heights(noisy, SurfaceParams(pilot="threshold"), None, spacing), atol=0.1e-6)
    std = np.full(noisy.shape, 10e-6)
    told = denoised_heights(noisy, SurfaceParams(pilot="learned"), std, spacing)
    assert np.isfinite(told).all() and not np.allclose(told, noisy, atol=0.5e-6)


def test_a_clean_map_that_says_it_is_clean_is_not_smoothed_away():
    """sigma 0 leaves a cell exactly as it is; a small sigma moves no cell by more than the
    threshold pilot does plus 4 sigmas, and keeps the furrows (their slope correlation)."""
    clean = _furrows()
    assert np.array_equal(learned_pilot(clean, 0.0, 1.5, 24), clean)
    half = np.zeros(clean.shape)
    half[:, 32:] = 10e-6
    noisy = clean + half / 10e-6 * _correlated(clean.shape, 10e-6, 5)
    out = learned_pilot(noisy, half, 1.5, 24)
    assert np.array_equal(out[:, :32], noisy[:, :32])  # the half that says it is clean
    small = learned_pilot(clean, 0.5e-6, 1.5, 24)
    threshold_moves = np.max(np.abs(threshold_pilot(clean, 0.5e-6, 1.5, 24) - clean))
    assert np.max(np.abs(small - clean)) <= threshold_moves + 4 * 0.5e-6 + 1e-12
    filtered = denoise_local(clean, 0.5e-6, 1.5, 24, pilot="learned")
    gx, fx = np.diff(clean, axis=1).ravel(), np.diff(filtered, axis=1).ravel()
    assert np.corrcoef(gx, fx)[0, 1] > 0.99


def test_the_learned_pilot_beats_the_threshold_pilot_on_skin_it_never_saw():
    """On a mesh of furrows the network never saw, with the bench's correlated error (25 µm over
    1.5 cells), the final filter's error with the learned pilot is below that with the threshold
    pilot (measured 8.4 against 9.5 µm; 17.9 µm with the noisy map itself as the pilot), and the
    pilot alone removes most of the error (8.7 µm of 25)."""
    clean = _furrows(96)
    noisy = clean + _correlated(clean.shape, 25e-6, 6)

    def rms(m):
        return float(np.sqrt(np.mean((m - clean) ** 2)))

    assert rms(learned_pilot(noisy, 25e-6, 1.5, 38)) < 0.5 * rms(noisy)
    learned = rms(denoise_local(noisy, 25e-6, 1.5, 38, pilot="learned"))
    assert learned < 0.95 * rms(denoise_local(noisy, 25e-6, 1.5, 38))
    assert learned < 0.6 * rms(denoise_local(noisy, 25e-6, 1.5, 38, pilot=noisy))


def test_the_learned_pilot_is_deterministic_and_tiles_seamlessly(monkeypatch):
    from palpation import learned_pilot as module

    clean = _furrows(96)
    noisy = clean + _correlated(clean.shape, 10e-6, 7)
    once = learned_pilot(noisy, 10e-6, 1.5, 24)
    assert np.array_equal(once, learned_pilot(noisy, 10e-6, 1.5, 24))
    monkeypatch.setattr(module, "TILE_CELLS", 64 + 2 * module.TILE_MARGIN_CELLS)  # 4 tiles over 96 cells
    tiled = learned_pilot(noisy, 10e-6, 1.5, 24)
    assert np.max(np.abs(tiled - once)) < 0.05 * 10e-6


def test_training_is_deterministic_from_its_seed(tmp_path):
    import torch

    from palpation.train_pilot import train

    kwargs = dict(steps=3, seed=11, lr=1e-3, val_every=3, threads=1, widths=(4, 8, 8), spacings_um=(100.0,),
                  validation_cases=((100.0, "white", 10.0, 0.0),))
    cards = [train(tmp_path / name, **kwargs) for name in ("a", "b")]
    a, b = (torch.load(tmp_path / n / "pilot_net.pt", weights_only=True)["state_dict"] for n in ("a", "b"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert cards[0]["log"][0]["train_loss"] == cards[1]["log"][0]["train_loss"]


def test_the_threshold_pilot_does_not_load_torch():
    code = ("import sys, numpy as np; from palpation.surface import SurfaceParams, denoised_heights; "
            "z = np.random.default_rng(0).normal(size=(48, 48)) * 1e-5; "
            "denoised_heights(z, SurfaceParams(pilot='threshold'), None, (80e-6, 80e-6)); "
            "print('torch' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "False"


def test_the_rule_for_the_default_says_no_when_any_part_fails():
    from palpation.bench_learned_pilot import default_rule

    def row(set_, sp, noise, level, change):
        return {"set": set_, "spacing_um": sp, "noise": noise, "level_um": level, "fidelity_change": change}

    grid = [row("held-out", 30.0, "correlated", 25.0, 0.05), row("tuning", 80.0, "white", 10.0, -0.005)]
    fast = [{"pilot": "learned", "side_cells": 2000, "wall_s": 4.0}]
    assert default_rule(grid, fast)["flip_default"]
    assert not default_rule(grid, [{"pilot": "learned", "side_cells": 2000, "wall_s": 12.0}])["flip_default"]
    worse = grid + [row("held-out", 100.0, "white", 50.0, -0.02)]
    assert not default_rule(worse, fast)["flip_default"] and default_rule(worse, fast)["cases_worse_than_tolerance"] == 1
    assert not default_rule([row("held-out", 30.0, "correlated", 25.0, -0.001)], fast)["flip_default"]


def test_the_progress_bar_counts_the_learned_pilots_steps():
    """With the learned pilot the steps announced are the steps done too (one threshold pass for
    the network, then one Wiener pass per level of the z_std_m ladder)."""
    from palpation.surface import SurfaceParams, touchable_heights

    class Bar:
        total, done = 0, 0

        def update(self, n=1):
            self.done += n
            assert self.done <= self.total

    clean = _furrows()
    noisy = clean + _correlated(clean.shape, 10e-6, 8)
    std = np.full(noisy.shape, 10e-6)
    std[:, :30] = 2e-6
    for z_std_m in (None, std):
        bar = Bar()
        touchable_heights(noisy, (80e-6, 80e-6), SurfaceParams(pilot="learned"), z_std_m, progress=bar)
        assert bar.done == bar.total > 0


@pytest.mark.parametrize("shape", [(6, 40), (5, 5), (9, 8), (16, 17)])
def test_the_learned_pilot_runs_on_thin_and_tiny_maps(shape):
    """Maps with a side of 8 cells or fewer reached the U-Net's deepest level as 1x1 and torch's
    reflect padding failed there; they are padded to twice the net's factor now."""
    from palpation.learned_pilot import learned_pilot

    rng = np.random.default_rng(1)
    z = rng.normal(0.0, 20e-6, shape)
    out = learned_pilot(z, 20e-6, 1.5, 8)
    assert out.shape == z.shape and np.isfinite(out).all()


def test_a_pilot_the_chosen_denoiser_would_ignore_is_refused():
    from palpation.surface import SurfaceParams

    for denoise in ("none", "white", "global"):
        with pytest.raises(ValueError, match="would ignore it"):
            SurfaceParams(denoise=denoise, pilot="learned")
    SurfaceParams(denoise="spectral", pilot="learned")  # the local filter: accepted


def test_an_oversized_weights_archive_is_refused_before_torch_reads_it(monkeypatch):
    import depth.fileio
    from palpation.pilot_net import PilotWeightsError, load_pilot_net

    monkeypatch.setattr(depth.fileio, "MAX_WEIGHTS_BYTES", 1024)
    with pytest.raises(PilotWeightsError, match="over the limit"):
        load_pilot_net(pilot_weights_path())
