"""Benchmark: the rendering choices of issue 13, measured on the tuning surface only.

Run as ``python -m palpation.bench_force_choices [--out assets/docs/reports]``.  Writes
``force_choices.md`` / ``.json``.  Every row is a raster at 10 mm/s on the *tuning* surfaces of
``palpate bench-noise`` (:func:`palpation.noise_bench.generated_surface`, skin seed 3, noise
seed 1) with 25 µm rms correlated error, scored against the clean surface (fidelity, buzz):

* the noise rejection: none, the global Wiener filter of the previous version, the locally
  adaptive filter (:mod:`palpation.local_wiener`, the default), at 30, 80 and 100 µm grids;
* the local filter's patch side on the skin (:data:`palpation.local_wiener.PATCH_MM`);
* the Kalman velocity's acceleration scale (:data:`palpation.velocity.DEFAULT_ACCELERATION_M_S2`),
  on the noisy and on the clean surface that says it is clean;
* the tip radius.

The held-out set of ``palpate bench-noise`` took no part in any of these choices; its figures
are in ``bench_noise.md``.
"""

from __future__ import annotations

import argparse
from contextlib import nullcontext
from unittest import mock
from pathlib import Path

import numpy as np

__all__ = ["main"]

SPACINGS_UM = (30.0, 80.0, 100.0)
PATCHES_MM = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
ACCELERATIONS_M_S2 = (0.25, 0.5, 1.0, 2.0, 8.0)
TIPS_UM = (50.0, 150.0, 300.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m palpation.bench_force_choices", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="assets/docs/reports", help="report folder")
    args = parser.parse_args(argv)
    from tqdm import tqdm

    from depth.estimation.heightfield import Heightfield
    from depth.report import markdown_table, write_report
    from palpation import local_wiener, velocity
    from palpation.noise_bench import add_noise, generated_surface, run_case
    from palpation.surface import DEFAULT_TIP_RADIUS_M, SurfaceParams

    surfaces = {sp: generated_surface(sp * 1e-6) for sp in SPACINGS_UM}
    noisy = {sp: add_noise(hf, "correlated", 25e-6, 1) for sp, hf in surfaces.items()}
    jobs = [("noise rejection", f"denoise={d}", sp, {"surface_params": SurfaceParams(denoise=d)}, None)
            for sp in SPACINGS_UM for d in ("none", "global", "wiener")]
    jobs += [("patch side (mm)", f"{mm:g}", sp, {}, (local_wiener, "PATCH_MM", mm)) for sp in SPACINGS_UM for mm in PATCHES_MM]
    jobs += [("Kalman acceleration (m/s^2)", f"{a:g}", 80.0, {}, (velocity, "DEFAULT_ACCELERATION_M_S2", a))
             for a in ACCELERATIONS_M_S2]
    jobs += [("tip radius (µm)", f"{t:g}", 80.0, {"surface_params": SurfaceParams(tip_radius_m=t * 1e-6)}, None)
             for t in TIPS_UM]
    rows = []
    for group, value, sp, options, setting in tqdm(jobs, desc="force choices"):
        with mock.patch.object(*setting) if setting else nullcontext():
            m = run_case(surfaces[sp], noisy[sp], 10.0, seed=1, **options)
            row = {"choice": group, "value": value, "spacing_um": sp, "fidelity": m["fidelity"], "buzz_mn": m["buzz_mn"]}
            if group.startswith("Kalman"):
                hf = surfaces[sp]
                clean = run_case(hf, Heightfield(hf.z, hf.spacing_m, hf.metadata, z_std_m=np.zeros_like(hf.z)), 10.0, seed=1)
                row.update(clean_fidelity=clean["fidelity"], clean_buzz_mn=clean["buzz_mn"])
        rows.append(row)
    cols = ["choice", "value", "spacing_um", "fidelity", "buzz_mn", "clean_fidelity", "clean_buzz_mn"]
    body = ("Tuning surfaces of `palpate bench-noise` only (skin seed 3, noise seed 1), 25 µm rms correlated error "
            "(1.5 cells), raster at 10 mm/s, default sim profile, scored against the clean surface; the Kalman rows also "
            "on the clean surface that says it is clean (`clean_*`). Defaults: denoise=wiener (locally adaptive), "
            f"patch {local_wiener.PATCH_MM:g} mm, acceleration {velocity.DEFAULT_ACCELERATION_M_S2:g} m/s^2, "
            f"tip {DEFAULT_TIP_RADIUS_M * 1e6:g} µm.\n\n"
            + markdown_table(cols, [[r.get(c) for c in cols] for r in rows]))
    write_report(Path(args.out) / "force_choices.md", "Rendering choices of issue 13 (tuning surface only)", body,
                 {"rows": rows}, command="python -m palpation.bench_force_choices " + " ".join(argv or []))
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
