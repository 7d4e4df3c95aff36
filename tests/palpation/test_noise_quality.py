"""Force quality against surface noise, scored against the clean surface (corners of ``palpate bench-noise``).

Each corner: a generated skin patch (6 mm, skin seed 5 -- not the bench's tuning seed 3), a
kind and level of added error, a grid spacing, a stroke speed; the raster is rendered with
the default surface and scored against the *clean* surface.  Bounds are the measured values
less a margin; the plain low-pass (a Gaussian of 100 µm, no denoising) must fail at least one
of them where the wrinkles matter.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from depth.estimation.heightfield import Heightfield
from depth.synthetic.skin_model import generate_skin
from palpation.denoise import estimate_noise_spectrum
from palpation.noise_bench import add_noise, run_case
from palpation.surface import SurfaceParams
from palpation.tip import tip_surface
from palpation.velocity import KalmanVelocity, LowpassVelocity

#: (noise, level m, spacing m, speed mm/s, min fidelity, most buzz the noise may add, mN).  The
#: buzz is compared with the clean surface's own: at 40 mm/s the clean texture itself puts
#: 20 mN above the buzz cutoff (300 Hz there), which no noise rejection can remove.
#: Measured with the 3 mm patch (force_quality.md, section 3): 0.890, 0.795, 0.910, 0.820, 0.534;
#: with the former 2 mm patch clamped to 64 cells: 0.883, 0.840, 0.915, 0.789, 0.472.
CORNERS = [
    ("correlated", 25e-6, 80e-6, 10.0, 0.83, 1.5),
    ("white", 10e-6, 30e-6, 5.0, 0.77, 1.0),  # 0.79 before the 3 mm patch, which trades this corner (0.840 -> 0.795)
    ("correlated", 25e-6, 100e-6, 20.0, 0.87, 5.0),
    ("correlated", 10e-6, 30e-6, 40.0, 0.77, 3.0),
    ("correlated", 25e-6, 30e-6, 10.0, 0.50, 1.0),  # the 30 µm target case: far under 0.75 (force_bound.md)
]
#: The target corner's absolute bound on buzz (mN): 25 µm correlated error, 80 µm grid, 10 mm/s.
MAX_BUZZ_MN = 2.0


def _clean(spacing_m: float) -> Heightfield:
    n = int(round(6e-3 / spacing_m))
    return Heightfield(generate_skin((n, n), spacing_m, seed=5).height_m, (spacing_m, spacing_m))


@pytest.mark.parametrize("kind,level,spacing,speed,min_fidelity,max_added_buzz_mn", CORNERS)
def test_noisy_surface_keeps_texture_and_stays_quiet(kind, level, spacing, speed, min_fidelity, max_added_buzz_mn):
    clean = _clean(spacing)
    m = run_case(clean, add_noise(clean, kind, level, seed=7), speed)
    base = run_case(clean, clean, speed)
    assert m["fidelity"] >= min_fidelity
    assert m["buzz_mn"] <= base["buzz_mn"] + max_added_buzz_mn


def test_the_former_patch_fails_the_30um_target_corner(monkeypatch):
    """The 30 µm corner's bound is one the former patch (2 mm, clamped to 64 cells) does not meet:
    on a 30 µm grid the window must hold 3 mm of skin, not 64 cells."""
    from palpation import local_wiener

    kind, level, spacing, speed, min_fidelity, _ = CORNERS[4]
    clean = _clean(spacing)
    noisy = add_noise(clean, kind, level, seed=7)
    monkeypatch.setattr(local_wiener, "PATCH_MM", 2.0)
    monkeypatch.setattr(local_wiener, "PATCH_CELLS_RANGE", (8, 64))
    assert run_case(clean, noisy, speed)["fidelity"] < min_fidelity


def test_a_plain_low_pass_that_flattens_the_wrinkles_fails():
    kind, level, spacing, speed, min_fidelity, _ = CORNERS[0]
    max_buzz_mn = MAX_BUZZ_MN
    clean = _clean(spacing)
    noisy = add_noise(clean, kind, level, seed=7)
    assert run_case(clean, noisy, speed)["fidelity"] >= min_fidelity  # the default rendering keeps the texture
    lowpassed = Heightfield(ndimage.gaussian_filter(noisy.z, 100e-6 / spacing).astype(np.float32), clean.spacing_m)
    m = run_case(clean, lowpassed, speed, surface_params=SurfaceParams(denoise="none"))
    assert m["buzz_mn"] <= max_buzz_mn  # quiet ...
    assert m["fidelity"] < min_fidelity  # ... but the texture is gone: the test catches it
    raw = run_case(clean, noisy, speed, surface_params=SurfaceParams(denoise="none", tip_radius_m=0.0,
                                                                     passband_cyc_per_mm=None))
    assert raw["buzz_mn"] > max_buzz_mn  # and rendering the noise as it is buzzes


def test_the_target_corner_stays_under_the_absolute_buzz_bound():
    kind, level, spacing, speed, _, _ = CORNERS[0]
    clean = _clean(spacing)
    assert run_case(clean, add_noise(clean, kind, level, seed=7), speed)["buzz_mn"] <= MAX_BUZZ_MN


def test_without_the_passivity_controller_the_target_corner_is_quiet():
    """The same corner with the passivity controller off: what the surface itself gives."""
    kind, level, spacing, speed, _, _ = CORNERS[0]
    clean = _clean(spacing)
    assert run_case(clean, add_noise(clean, kind, level, seed=7), speed, passivity=False)["buzz_mn"] <= MAX_BUZZ_MN


def test_the_passivity_controller_adds_no_buzz_on_clean_texture(monkeypatch):
    """The smooth law adds at most 0.3 mN to the clean surface's own buzz; the one-tick switch
    law it replaced (issue 12) adds more than 1 mN there."""
    import palpation.servo

    clean = _clean(80e-6)
    off = run_case(clean, clean, 10.0, passivity=False)["buzz_mn"]
    assert run_case(clean, clean, 10.0)["buzz_mn"] <= off + 0.3
    switch = palpation.servo.PassivityController
    monkeypatch.setattr(palpation.servo, "PassivityController", lambda *a, **k: switch(*a, law="switch", **k))
    assert run_case(clean, clean, 10.0)["buzz_mn"] > off + 1.0


def test_a_surface_that_says_it_is_clean_is_not_smoothed_away():
    clean = _clean(80e-6)
    says = Heightfield(clean.z, clean.spacing_m, z_std_m=np.full(clean.z.shape, 0.1e-6, np.float32))
    assert run_case(clean, says, 10.0)["fidelity"] >= 0.9


def test_uncertainty_smooths_only_where_it_is_claimed():
    from palpation.surface import denoised_heights

    clean = _clean(40e-6)
    noisy = add_noise(clean, "white", 20e-6, seed=3)
    std = np.full(clean.z.shape, 0.05e-6, np.float32)
    std[:, : clean.z.shape[1] // 2] = 20e-6  # the left half says it is noisy
    out = denoised_heights(noisy.z, SurfaceParams(), std, noisy.spacing_m)
    half = clean.z.shape[1] // 2
    right = out[:, half + 8:] - noisy.z[:, half + 8:]
    left_err = np.std(out[8:-8, 8:half - 8] - clean.z[8:-8, 8:half - 8])
    assert np.abs(right).max() < 1e-6  # the clean half keeps its heights
    assert left_err < 0.6 * 20e-6  # the noisy half is denoised


@pytest.mark.parametrize("kind,corr", [("white", 0.0), ("correlated", 1.5)])
def test_spectral_noise_floor_finds_level_and_correlation(kind, corr):
    clean = _clean(80e-6)
    est = estimate_noise_spectrum(add_noise(clean, kind, 25e-6, seed=9).z)
    assert est.std_m == pytest.approx(25e-6, rel=0.3)
    assert est.correlation_cells == pytest.approx(corr, abs=0.5)


def test_tip_rides_over_a_narrow_groove_and_keeps_a_plane():
    z = np.zeros((21, 41))
    assert np.array_equal(tip_surface(z, (10e-6, 10e-6), 50e-6), z)
    groove = z.copy()
    groove[:, 20] = -40e-6  # 10 µm wide, 40 µm deep: a 50 µm tip cannot reach its bottom
    out = tip_surface(groove, (10e-6, 10e-6), 50e-6)
    assert out[10, 20] > -2e-6 and out[10, 0] == 0.0
    bump = z.copy()
    bump[10, 20] = 30e-6
    out = tip_surface(bump, (10e-6, 10e-6), 50e-6)
    assert out[10, 20] == pytest.approx(30e-6) and out[10, 21] == pytest.approx(30e-6 + np.sqrt(50e-6**2 - 10e-6**2) - 50e-6)


def test_kalman_velocity_beats_the_low_pass_on_a_coarse_encoder():
    res, period, v = 55e-6, 1e-3, 0.04
    t = np.arange(3000) * period
    x = 0.01 * np.sin(2 * np.pi * 1.0 * t) + v * t  # a stroke with a 1 Hz wobble
    true_v = 0.01 * 2 * np.pi * np.cos(2 * np.pi * t) + v
    q = np.round(x / res) * res
    errors = {}
    for name, est in (("kalman", KalmanVelocity(period, res)), ("lowpass", LowpassVelocity(period))):
        out = np.array([est.update(float(p), 0.0, 0.0)[0] for p in q])
        errors[name] = float(np.sqrt(np.mean((out[500:] - true_v[500:]) ** 2)))
    assert errors["kalman"] < 0.5 * errors["lowpass"]


def test_a_claim_of_more_noise_than_the_spectrum_holds_is_capped():
    """z_std_m is checked against the map's own spectrum: a consistent claim stands, an inflated
    one (a clean map said to be 40 µm uncertain, as a depth estimate's lost relief makes it) is
    scaled down, so the texture is not smoothed away for it."""
    from palpation.denoise import claim_scale, denoise_with_std

    clean = _clean(80e-6)
    z0 = clean.z.astype(np.float64)
    zn = add_noise(clean, "correlated", 25e-6, seed=7).z.astype(np.float64)
    assert claim_scale(zn, np.full_like(zn, 25e-6)) > 0.8  # measured 0.93
    assert claim_scale(z0, np.full_like(z0, 40e-6)) < 0.4  # measured 0.28
    inflated = np.full_like(z0, 40e-6)
    capped = denoise_with_std(z0, inflated, patch_cells=24)
    taken = denoise_with_std(z0, inflated, patch_cells=24, check_claim=False)
    rms = lambda z: float(np.sqrt(np.mean((z - z0) ** 2)))  # noqa: E731
    assert rms(capped) < 0.6 * rms(taken)  # measured 6.1 against 14.6 µm
