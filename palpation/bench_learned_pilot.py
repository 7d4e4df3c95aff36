"""Benchmark: the local Wiener filter's threshold pilot against the learned pilot.

Run as ``python -m palpation.bench_learned_pilot [--out assets/docs/reports/force_learned_pilot]``.
Writes into ``--out``:

* ``bench_noise_threshold.md`` / ``bench_noise_learned.md`` (``.json``, ``.png``): ``palpate
  bench-noise`` itself (:func:`palpation.noise_bench.run`) with each pilot, white and correlated
  error at 0/10/25/50 µm, grids of 30/80/100 µm, 10 mm/s, tuning and held-out surfaces (its
  "Against the issue's targets" table included);
* ``learned_pilot.md`` / ``.json`` / ``.png``: (1) the target case (25 µm correlated, as
  ``python -m palpation.bench_force_bound``): each pilot rendered blind and with the true
  ``z_std_m``, the learned pilot's map rendered alone (no Wiener stage) and the oracle (the clean
  surface as pilot, a bound); (2) the two bench-noise grids side by side, the difference per
  case and the rule for the default (better on the held-out surfaces at the 30 µm target case,
  nowhere else worse by more than :data:`TOLERANCE`) evaluated on them; (3) the learned pilot's
  time on a 400² and a 2000² map beside the threshold pilot's on the same maps, in the same run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "TOLERANCE", "default_rule"]

SPACINGS_UM = (30.0, 80.0, 100.0)
LEVELS_UM = (0.0, 10.0, 25.0, 50.0)
LEVEL_M = 25e-6
SPEED_MM_S = 10.0
#: How much worse (fidelity) the learned pilot may be in a case other than the target one.
TOLERANCE = 0.01
#: Time the learned pilot may take on a 2000² map for the default (seconds of wall time).
MAX_2000_S = 10.0
PILOTS = ("threshold", "learned")


def _bench_noise(pilot: str, out: Path, spacings, quiet: bool) -> dict:
    """``palpate bench-noise`` with ``pilot``; its JSON result."""
    import json

    from palpation import noise_bench

    parser = argparse.ArgumentParser()
    noise_bench.add_arguments(parser)
    argv = ["--noise", "white", "correlated", "--levels-um", *map(str, LEVELS_UM), "--speeds-mm-s", str(SPEED_MM_S),
            "--spacings-um", *map(str, spacings), "--pilot", pilot, "--out", str(out),
            "--report-name", f"bench_noise_{pilot}"] + (["--quiet"] if quiet else [])
    args = parser.parse_args(argv)
    args.command_line = "palpate bench-noise " + " ".join(argv)
    noise_bench.run(args)
    return json.loads((out / f"bench_noise_{pilot}.json").read_text())


def _target_case(spacings, quiet: bool) -> list[dict]:
    """Rows of section 1: per set, grid and noise seed, fidelity / buzz of each variant."""
    from tqdm import tqdm

    from depth.estimation.heightfield import Heightfield
    from palpation.learned_pilot import learned_pilot
    from palpation.local_wiener import denoise_local, patch_cells
    from palpation.noise_bench import CORRELATION_CELLS, add_noise, generated_surface, run_case
    from palpation.surface import SurfaceParams

    rows = []
    jobs = [(s, sp, seed) for sp in spacings for s, seeds in (("tuning", (1,)), ("held-out", (101, 102))) for seed in seeds]
    for surface_set, sp, seed in tqdm(jobs, desc="target case", disable=quiet):
        hf = generated_surface(sp * 1e-6, held_out=surface_set == "held-out")
        noisy = add_noise(hf, "correlated", LEVEL_M, seed)
        z = noisy.z.astype(np.float64)
        flat = SurfaceParams(denoise="none")

        def as_hf(m, **kw):
            return Heightfield(np.asarray(m, np.float32), hf.spacing_m, hf.metadata, **kw)

        says = as_hf(z, z_std_m=np.full(z.shape, LEVEL_M, np.float32))
        variants = [(f"{p}, blind", noisy, SurfaceParams(pilot=p)) for p in PILOTS]
        variants += [(f"{p}, says z_std_m", says, SurfaceParams(pilot=p)) for p in PILOTS]
        variants += [("learned pilot alone (no Wiener stage)",
                      as_hf(learned_pilot(z, LEVEL_M, CORRELATION_CELLS, patch_cells(hf.spacing_m))), flat),
                     ("oracle local (clean pilot)", as_hf(denoise_local(z, LEVEL_M, CORRELATION_CELLS,
                                                                        patch_cells(hf.spacing_m), pilot=hf.z)), flat)]
        for name, surface, params in variants:
            m = run_case(hf, surface, SPEED_MM_S, seed=seed, surface_params=params)
            rows.append({"set": surface_set, "spacing_um": sp, "seed": seed, "method": name,
                         "fidelity": m["fidelity"], "buzz_mn": m["buzz_mn"]})
    return rows


def _grid_rows(results: dict) -> list[dict]:
    """Both pilots' bench-noise cases, averaged over noise seeds, side by side."""
    groups: dict[tuple, dict] = {}
    for pilot, result in results.items():
        for c in result["cases"]:
            key = (c["surface"].split(" ")[0], round(c["spacing_um"], 3), c["noise"], c["level_um"], c["speed_mm_s"])
            groups.setdefault(key, {p: [] for p in results})[pilot].append(c)
    rows = []
    for key, by in sorted(groups.items()):
        row = dict(zip(("set", "spacing_um", "noise", "level_um", "speed_mm_s"), key))
        for pilot, cases in by.items():
            row[f"{pilot}_fidelity"] = float(np.nanmean([c["fidelity"] for c in cases]))
            row[f"{pilot}_buzz_mn"] = float(np.mean([c["buzz_mn"] for c in cases]))
        row["fidelity_change"] = row["learned_fidelity"] - row["threshold_fidelity"]
        rows.append(row)
    return rows


def default_rule(grid: list[dict], timing: list[dict]) -> dict:
    """The rule for making the learned pilot the default, evaluated on the measurements: better on
    the held-out surfaces at the 30 µm target case (25 µm correlated), no case of the grid worse
    by more than :data:`TOLERANCE`, under :data:`MAX_2000_S` on a 2000² map."""
    target = [r for r in grid if r["set"] == "held-out" and r["spacing_um"] == 30.0 and r["noise"] == "correlated"
              and r["level_um"] == 25.0]
    worse = [r for r in grid if r["fidelity_change"] < -TOLERANCE]
    big = [t for t in timing if t["side_cells"] == 2000 and t["pilot"] == "learned"]
    better = bool(target) and all(r["fidelity_change"] > 0 for r in target)
    fast = bool(big) and big[0]["wall_s"] < MAX_2000_S
    return {"better_at_held_out_30um_target": better, "cases_worse_than_tolerance": len(worse),
            "worse_cases": [{k: r[k] for k in ("set", "spacing_um", "noise", "level_um", "fidelity_change")} for r in worse],
            "learned_2000_wall_s": big[0]["wall_s"] if big else None, "fast_enough": fast,
            "flip_default": bool(better and not worse and fast)}


def _timing(repeat: int = 2) -> list[dict]:
    """Wall and CPU seconds (best of ``repeat``) of each pilot alone on a 400² and a 2000² map (a
    30 µm tuning surface with 25 µm correlated error, tiled), measured in the same run."""
    from palpation.learned_pilot import INFERENCE_THREADS, learned_pilot, load_pilot
    from palpation.local_wiener import patch_cells, threshold_pilot
    from palpation.noise_bench import CORRELATION_CELLS, add_noise, generated_surface

    base = add_noise(generated_surface(30e-6), "correlated", LEVEL_M, 1).z.astype(np.float64)
    load_pilot()  # loading the weights once is not the pilot's time
    out = []
    for side in (400, 2000):
        reps = -(-side // base.shape[0])
        z = np.tile(base, (reps, reps))[:side, :side]
        runs = {"learned": lambda: learned_pilot(z, LEVEL_M, CORRELATION_CELLS, patch_cells(30e-6)),
                "threshold": lambda: threshold_pilot(z, LEVEL_M, CORRELATION_CELLS, patch_cells(30e-6))}
        for name, run in runs.items():
            cpu, wall = float("inf"), float("inf")
            for _ in range(repeat if side <= 400 else 1):
                t, w = time.process_time(), time.perf_counter()
                run()
                cpu, wall = min(cpu, time.process_time() - t), min(wall, time.perf_counter() - w)
            out.append({"pilot": name, "side_cells": side, "threads": INFERENCE_THREADS if name == "learned" else 1,
                        "wall_s": wall, "cpu_s": cpu})
    return out


def _plot(grid: list[dict], path: Path) -> None:
    """Fidelity against the noise level per grid, both pilots (solid threshold, dashed learned)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from depth.fileio import save_figure_png

    spacings = sorted({r["spacing_um"] for r in grid})
    fig, axes = plt.subplots(1, len(spacings), figsize=(4.2 * len(spacings) + 2, 3.8), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for col, sp in enumerate(spacings):
        ax = axes[0, col]
        for k, (surface_set, kind) in enumerate((s, n) for s in ("tuning", "held-out") for n in ("white", "correlated")):
            rows = sorted((r for r in grid if r["spacing_um"] == sp and r["set"] == surface_set
                           and r["noise"] in (kind, "none")), key=lambda r: r["level_um"])
            if not rows:
                continue
            levels = [r["level_um"] for r in rows]
            for pilot, ls in (("threshold", "-"), ("learned", "--")):
                ax.plot(levels, [r[f"{pilot}_fidelity"] for r in rows], ls=ls, marker="o", ms=3,
                        color=colours[k], label=f"{surface_set} {kind}, {pilot}")
        ax.axhline(0.75, color="grey", lw=0.8, ls=":")
        ax.set(title=f"{sp:g} µm grid", xlabel="added error, µm rms", ylabel="fidelity vs the clean surface", ylim=(0, 1))
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle("threshold (solid) vs learned (dashed) pilot, 10 mm/s; dotted: the 0.75 target")
    fig.tight_layout()
    save_figure_png(fig, path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m palpation.bench_learned_pilot", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="assets/docs/reports/force_learned_pilot", help="report folder")
    parser.add_argument("--spacings-um", nargs="+", type=float, default=list(SPACINGS_UM), help="grid spacings, µm")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    if not all(0.1 <= v <= 1000.0 for v in args.spacings_um):
        parser.error("--spacings-um must lie within 0.1-1000 µm")
    from depth.report import command_line, markdown_table, write_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    target = _target_case(args.spacings_um, args.quiet)
    results = {p: _bench_noise(p, out, args.spacings_um, args.quiet) for p in PILOTS}
    grid = _grid_rows(results)
    timing = _timing()
    rule = default_rule(grid, timing)
    _plot(grid, out / "learned_pilot.png")

    methods = list(dict.fromkeys(r["method"] for r in target))
    groups = [(s, sp) for s in ("tuning", "held-out") for sp in args.spacings_um]

    def mean(key, s, sp, m):
        return float(np.mean([r[key] for r in target if r["set"] == s and r["spacing_um"] == sp and r["method"] == m]))

    gcols = ["set", "spacing_um", "noise", "level_um", "threshold_fidelity", "learned_fidelity", "fidelity_change",
             "threshold_buzz_mn", "learned_buzz_mn"]
    body = "\n".join([
        "The locally adaptive Wiener filter (`palpation.local_wiener.denoise_local`) with its own pilot "
        "(hard thresholding) and with the learned pilot (`palpation.learned_pilot`, weights "
        "`assets/pilot/pilot_net.pt`, trained on the tuning surface only: `assets/pilot/model_card.md`). "
        "The second stage, the empirical Wiener gain on the data, is the same. Raster at 10 mm/s, default sim "
        "profile, rigid surface, scored against the clean surface; tuning: skin seed 3, noise seed 1; held out: "
        "skin variant `HELD_OUT_SKIN` seed 11, noise seeds 101, 102 (means).", "",
        "![fidelity against noise level, both pilots](learned_pilot.png)", "",
        "## 1. The target case: 25 µm correlated error (fidelity / buzz mN)", "",
        markdown_table(["method"] + [f"{s} {sp:g} µm" for s, sp in groups],
                       [[m] + [f"{mean('fidelity', s, sp, m):.3f} / {mean('buzz_mn', s, sp, m):.2f}" for s, sp in groups]
                        for m in methods]),
        "`blind`: the file carries no `z_std_m` (the spectral fit estimates the error, as in the bench); "
        "`says z_std_m`: it carries the true 25 µm. `learned pilot alone`: the network's map rendered as it is. "
        "`oracle`: the clean surface as the pilot (a bound, not a filter).", "",
        "## 2. The bench-noise grid, both pilots (10 mm/s)", "",
        "From [bench_noise_threshold.md](bench_noise_threshold.md) and [bench_noise_learned.md](bench_noise_learned.md) "
        "(each with its table against the issue's targets). `none`: the clean surface rendered blind; "
        "`none, says clean`: with `z_std_m` = 0.", "",
        markdown_table(gcols, [[r[k] for k in gcols] for r in grid]),
        "## 3. Time of each pilot alone (CPU, this machine)", "",
        markdown_table(["pilot", "side_cells", "threads", "wall_s", "cpu_s"],
                       [[t[k] for k in ("pilot", "side_cells", "threads", "wall_s", "cpu_s")] for t in timing]),
        "A 30 µm tuning map with 25 µm correlated error, tiled; best of 2 at 400², one run at 2000²; the "
        "threshold pilot with the 3 mm patch (100 cells). Once per surface, before the servo loop starts.", "",
        "## The rule for the default", "",
        f"Learned pilot the default only if better on the held-out surfaces at the 30 µm target case, no case of "
        f"the grid worse by more than {TOLERANCE:g} in fidelity, and under {MAX_2000_S:g} s on a 2000² map.", "",
        markdown_table(["better at held-out 30 µm target", "cases worse than tolerance", "learned 2000² wall s",
                        "fast enough", "flip the default"],
                       [[rule["better_at_held_out_30um_target"], rule["cases_worse_than_tolerance"],
                         rule["learned_2000_wall_s"], rule["fast_enough"], rule["flip_default"]]]),
        ("Cases worse than the tolerance: " + "; ".join(
            f"{w['set']} {w['spacing_um']:g} µm {w['noise']} {w['level_um']:g} µm ({w['fidelity_change']:+.3f})"
            for w in rule["worse_cases"]) if rule["worse_cases"] else "No case is worse than the tolerance.")])
    write_report(out / "learned_pilot.md", "Threshold pilot against learned pilot (local Wiener filter)", body,
                 {"target_case": target, "grid": grid, "timing": timing, "rule": rule},
                 command=command_line("python -m palpation.bench_learned_pilot", argv))
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
