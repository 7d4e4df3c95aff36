"""Benchmark: how far can filtering go?  Oracle bounds of the touchable surface's noise rejection.

Run as ``python -m palpation.bench_force_bound [--out assets/docs/reports]``.  Writes
``force_bound.md`` / ``.json``.  On the surfaces of ``palpate bench-noise`` (tuning: skin seed 3,
noise seed 1; held-out: skin variant :data:`palpation.noise_bench.HELD_OUT_SKIN`, noise seeds
101, 102) with the target's error (25 µm rms, Gaussian-correlated over
:data:`palpation.noise_bench.CORRELATION_CELLS` cells), a raster at 10 mm/s on the default sim
profile, scored against the clean surface as the bench scores it:

* ``no denoising``; ``default, blind`` (the rendering as shipped, which the bench's noisy
  copies get: they carry no ``z_std_m``, so the spectral fit estimates the error);
  ``default, says z_std_m`` (the same file carrying the true 25 µm as ``z_std_m``);
* three *oracles*, each handed the clean surface (not realisable; upper bounds):
  ``oracle Wiener (true spectra)`` -- the linear shift-invariant Wiener filter with the clean
  surface's power spectrum (2-D periodogram smoothed as the shipped filter smooths its own)
  and the error's true spectrum: the best linear filter for these spectra;
  ``oracle Wiener (per-bin power)`` -- the same with the clean periodogram unsmoothed (it
  knows every frequency's power of this very surface);
  ``oracle local (clean pilot)`` -- the shipped locally adaptive filter's second stage with the
  clean surface as its pilot (:func:`palpation.local_wiener.denoise_local`, ``pilot=``).
  The filtered maps are rendered with ``denoise="none"`` and the default tip and band limit.

A second table splits the texture band (0.3-5 cycles/mm) into octaves and gives, per band, the
power of the error's slope over the skin's (along x, the raster's direction; 2-D periodograms
of the clean map and of the added error): where that ratio is far above 1 no filter that sees
only the noisy map's spectrum can tell them apart.  The load-time cost of the default denoising
on the bundled sample is measured beside it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "band_noise_to_signal", "oracle_wiener", "OCTAVES_CYC_PER_MM"]

SPACINGS_UM = (30.0, 80.0, 100.0)
LEVEL_M = 25e-6
SPEED_MM_S = 10.0
#: Octave bands of the texture band, cycles/mm on the skin.
OCTAVES_CYC_PER_MM = (0.3, 0.6, 1.25, 2.5, 5.0)


def oracle_wiener(clean: np.ndarray, noisy: np.ndarray, noise, smoothed: bool = True) -> np.ndarray:
    """Linear shift-invariant Wiener filter of ``noisy`` with the *clean* map's power spectrum
    (``smoothed``: as :func:`palpation.denoise.denoise_wiener` smooths its own; else the raw
    periodogram) and ``noise`` (:class:`palpation.denoise.NoiseSpectrum`): an upper bound, not
    a filter (it needs the clean map)."""
    from palpation.denoise import _Spectrum

    signal, observed = _Spectrum(np.asarray(clean, np.float64)), _Spectrum(np.asarray(noisy, np.float64))
    s = signal.smoothed_power() if smoothed else np.abs(signal.fft) ** 2 / (signal.ext_shape[0] * signal.ext_shape[1])
    n = noise.power(observed.radius, observed.radius)
    return observed.filtered(s / np.maximum(s + n, 1e-300))


def band_noise_to_signal(clean: np.ndarray, error: np.ndarray, spacing_m: float,
                         edges_cyc_per_mm=OCTAVES_CYC_PER_MM) -> list[float]:
    """Power of ``error``'s x-slope over ``clean``'s in each band between ``edges_cyc_per_mm``
    (2-D periodograms, radial frequency on the skin), then over the whole span."""
    d_mm = spacing_m * 1e3

    def slope_power(a):
        a = np.asarray(a, np.float64) - np.mean(a)
        fy = np.fft.fftfreq(a.shape[0], d_mm)[:, None]
        fx = np.fft.fftfreq(a.shape[1], d_mm)[None, :]
        return np.abs(np.fft.fft2(a) * fx) ** 2, np.hypot(fx, fy)

    s, f = slope_power(clean)
    n, _ = slope_power(error)
    spans = list(zip(edges_cyc_per_mm[:-1], edges_cyc_per_mm[1:])) + [(edges_cyc_per_mm[0], edges_cyc_per_mm[-1])]
    return [float(n[(f >= lo) & (f < hi)].sum() / max(s[(f >= lo) & (f < hi)].sum(), 1e-300)) for lo, hi in spans]


def _load_time_s(repeat: int = 3) -> list[dict]:
    """CPU seconds (best of ``repeat``, ``time.process_time``: the machine is shared) of the
    default denoising of the bundled sample (it carries ``z_std_m``), with the shipped patch and,
    as the reference measured in the same run, with the former one (2 mm, at most 64 cells)."""
    from depth.estimation.heightfield import load_heightfield
    from palpation import local_wiener
    from unittest import mock
    from palpation.samples import sample_heightfield_path
    from palpation.surface import SurfaceParams, denoised_heights

    hf = load_heightfield(sample_heightfield_path())
    out = []
    for name, mm, cells in (("shipped", local_wiener.PATCH_MM, local_wiener.PATCH_CELLS_RANGE), ("former", 2.0, (8, 64))):
        with mock.patch.multiple(local_wiener, PATCH_MM=mm, PATCH_CELLS_RANGE=cells):
            cpu, wall = float("inf"), float("inf")
            for _ in range(repeat):
                t, w = time.process_time(), time.perf_counter()
                denoised_heights(hf.z, SurfaceParams(), hf.z_std_m, hf.spacing_m)
                cpu, wall = min(cpu, time.process_time() - t), min(wall, time.perf_counter() - w)
            out.append({"patch": name, "patch_mm": mm, "patch_cells": local_wiener.patch_cells(hf.spacing_m),
                        "shape": f"{hf.z.shape[0]}x{hf.z.shape[1]}", "spacing_um": hf.spacing_m[1] * 1e6,
                        "cpu_s": cpu, "wall_s": wall})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m palpation.bench_force_bound", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="assets/docs/reports", help="report folder")
    parser.add_argument("--spacings-um", nargs="+", type=float, default=list(SPACINGS_UM), help="grid spacings, µm")
    args = parser.parse_args(argv)
    from tqdm import tqdm

    from depth.estimation.heightfield import Heightfield
    from depth.report import command_line, markdown_table, write_report
    from palpation.denoise import NoiseSpectrum
    from palpation.local_wiener import denoise_local, patch_cells
    from palpation.noise_bench import CORRELATION_CELLS, add_noise, generated_surface, run_case
    from palpation.surface import SurfaceParams

    noise_model = NoiseSpectrum(LEVEL_M, CORRELATION_CELLS, "true")
    jobs = [(s, sp, seed) for sp in args.spacings_um for s, seeds in (("tuning", (1,)), ("held-out", (101, 102)))
            for seed in seeds]
    rows, bands = [], []
    for surface_set, sp, seed in tqdm(jobs, desc="force bound"):
        hf = generated_surface(sp * 1e-6, held_out=surface_set == "held-out")
        noisy = add_noise(hf, "correlated", LEVEL_M, seed)
        clean, z = hf.z.astype(np.float64), noisy.z.astype(np.float64)
        flat = SurfaceParams(denoise="none")

        def as_hf(m, **kw):
            return Heightfield(np.asarray(m, np.float32), hf.spacing_m, hf.metadata, **kw)

        variants = [("no denoising", noisy, flat), ("default, blind", noisy, None),
                    ("default, says z_std_m", as_hf(z, z_std_m=np.full(z.shape, LEVEL_M, np.float32)), None),
                    ("oracle Wiener (true spectra)", as_hf(oracle_wiener(clean, z, noise_model)), flat),
                    ("oracle Wiener (per-bin power)", as_hf(oracle_wiener(clean, z, noise_model, smoothed=False)), flat),
                    ("oracle local (clean pilot)", as_hf(denoise_local(z, LEVEL_M, CORRELATION_CELLS,
                                                                       patch_cells(hf.spacing_m), pilot=clean)), flat)]
        for name, surface, params in variants:
            m = run_case(hf, surface, SPEED_MM_S, seed=seed, surface_params=params)
            rows.append({"set": surface_set, "spacing_um": sp, "seed": seed, "method": name,
                         "fidelity": m["fidelity"], "buzz_mn": m["buzz_mn"]})
        ratios = band_noise_to_signal(clean, z - clean, hf.spacing_m[1])
        bands.append({"set": surface_set, "spacing_um": sp, "seed": seed, "ratios": ratios})
    cost = _load_time_s()

    methods = list(dict.fromkeys(r["method"] for r in rows))
    groups = [(s, sp) for s in ("tuning", "held-out") for sp in args.spacings_um]

    def mean(key, s, sp, method):
        return float(np.mean([r[key] for r in rows if r["set"] == s and r["spacing_um"] == sp and r["method"] == method]))

    table = markdown_table(["method"] + [f"{s} {sp:g} µm" for s, sp in groups],
                           [[m] + [f"{mean('fidelity', s, sp, m):.3f} / {mean('buzz_mn', s, sp, m):.2f}"
                                   for s, sp in groups] for m in methods])
    edges = OCTAVES_CYC_PER_MM
    band_cols = [f"{lo:g}-{hi:g}" for lo, hi in zip(edges[:-1], edges[1:])] + [f"{edges[0]:g}-{edges[-1]:g} (all)"]
    band_rows = []
    for s, sp in groups:
        sel = [b["ratios"] for b in bands if b["set"] == s and b["spacing_um"] == sp]
        ell_um = CORRELATION_CELLS * sp
        band_rows.append([s, sp, ell_um, 1e3 / (2 * np.pi * ell_um)] + list(np.mean(sel, axis=0)))
    body = "\n".join([
        f"25 µm rms error correlated over {CORRELATION_CELLS:g} cells (the bench's `correlated`), raster at "
        f"{SPEED_MM_S:g} mm/s, default sim profile, rigid surface; fidelity / buzz (mN) against the clean surface, "
        "means over noise seeds (tuning: seed 1; held-out: 101, 102). The oracles are handed the clean surface: "
        "they are bounds, not filters.", "",
        "## Fidelity / buzz per method", "", table,
        "## Error slope power over skin slope power, per band (cycles/mm)", "",
        "`corr_um`: the error's correlation length on the skin (1.5 cells); `peak_cyc_per_mm`: where its slope "
        "spectrum peaks, 1 / (2 pi corr). A ratio r caps the correlation of the unfiltered slope at 1/sqrt(1 + r).", "",
        markdown_table(["set", "spacing_um", "corr_um", "peak_cyc_per_mm"] + band_cols, band_rows),
        "## Load-time cost of the default denoising (bundled sample)", "",
        markdown_table(["patch", "patch_mm", "patch_cells", "shape", "spacing_um", "cpu_s", "wall_s"],
                       [[c[k] for k in ("patch", "patch_mm", "patch_cells", "shape", "spacing_um", "cpu_s", "wall_s")]
                        for c in cost]),
        "Best of 3: CPU seconds of this process (the machine is shared: the wall time is the other processes' as "
        "much as this code's), once per surface at load time, not per servo tick (`z_std_m` ladder included)."])
    write_report(Path(args.out) / "force_bound.md", "Oracle bounds of the noise rejection (25 µm correlated error)",
                 body, {"rows": rows, "bands": bands, "band_edges_cyc_per_mm": list(edges), "load_time": cost},
                 command=command_line("python -m palpation.bench_force_bound", argv))
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
