"""``palpate bench-noise``: force quality on noisy copies of a clean surface, against the clean one.

The same strokes (a raster of 3 lines over the patch's centre, seeded hand) are rendered on the clean
heightfield and on copies with added error -- ``white`` (independent per cell) or
``correlated`` (white through a Gaussian of :data:`CORRELATION_CELLS` cells, rescaled to the
rms level: the kind of error a depth estimate has) -- at each level and speed.  Every run is
scored against the *clean* surface (:mod:`palpation.metrics`: texture fidelity and in-band
force error in the skin's texture band, buzz above the buzz cutoff, the largest sliding
force step).  A table (Markdown + JSON, :func:`depth.report.write_report`) and a plot of
fidelity and buzz against the noise level are written; the exit status says whether the
bounds given (``--min-fidelity``, ``--max-buzz-mn``) held in every case.

Without ``--heightfield`` the surfaces are generated skin patches (:func:`generated_surface`):
the *tuning* set (skin seed 3, the default skin model, noise seed 1 -- the only data any
default of the renderer was chosen on) and a *held-out* set (skin seed 11 of a different
skin variant, :data:`HELD_OUT_SKIN`, noise seeds from 101) that no parameter saw.

``--profiles`` adds a table per device profile (25 µm correlated error at 10 mm/s): buzz and
steps with the servo loop's Kalman velocity and with the driver-style low-pass velocity of
earlier versions, and each velocity estimator's error on the profile's encoder
(:func:`palpation.velocity.velocity_errors`).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy import ndimage

from depth.estimation.heightfield import Heightfield
from depth.synthetic.skin_model import SkinParameters, generate_skin

__all__ = ["add_noise", "generated_surface", "run_case", "bench_noise", "HELD_OUT_SKIN", "CORRELATION_CELLS",
           "NOISE_KINDS", "add_arguments", "run"]

NOISE_KINDS = ("white", "correlated")
#: Correlation length (Gaussian standard deviation, cells) of the ``correlated`` error.
CORRELATION_CELLS = 1.5
#: A skin variant no default was chosen on: deeper wrinkles, wider and sparser furrows.
HELD_OUT_SKIN = SkinParameters(wrinkle_depth_m=100e-6, wrinkle_width_m=110e-6, furrow_spacing_m=0.7e-3,
                               furrow_width_m=60e-6, furrow_depth_m=40e-6, n_wrinkles=4)
#: Grid of the generated (tuning) surface of the per-profile table: the bundled sample's, metres.
PROFILE_SPACING_M = 80e-6
#: Size of a generated patch, metres (square).
PATCH_M = 12e-3


def add_noise(hf: Heightfield, kind: str, level_m: float, seed: int,
              correlation_cells: float = CORRELATION_CELLS) -> Heightfield:
    """A copy of ``hf`` with ``level_m`` rms error of ``kind`` (``white`` | ``correlated``)."""
    if kind not in NOISE_KINDS:
        raise ValueError(f"--noise must be one of {', '.join(NOISE_KINDS)}, got {kind!r}")
    noise = np.random.default_rng(seed).standard_normal(hf.z.shape)
    if kind == "correlated":
        noise = ndimage.gaussian_filter(noise, correlation_cells, mode="wrap")
    noise *= level_m / max(float(noise.std()), 1e-30)
    return Heightfield((hf.z + noise).astype(np.float32), hf.spacing_m, dict(hf.metadata, noise=kind))


def generated_surface(spacing_m: float, held_out: bool = False) -> Heightfield:
    """A clean generated skin patch of :data:`PATCH_M` at ``spacing_m`` (tuning or held-out set)."""
    n = int(round(PATCH_M / spacing_m))
    patch = generate_skin((n, n), spacing_m, seed=11 if held_out else 3,
                          parameters=HELD_OUT_SKIN if held_out else None)
    return Heightfield(patch.height_m, (spacing_m, spacing_m), {"generator": "generate_skin",
                                                                  "set": "held-out" if held_out else "tuning"})


@dataclass(frozen=True)
class Case:
    """One row of the benchmark."""

    surface: str
    spacing_um: float
    noise: str
    level_um: float
    speed_mm_s: float
    seed: int
    fidelity: float
    buzz_mn: float
    in_band_error_mn: float
    grid_band_mn: float
    step_mn: float


def run_case(clean: Heightfield, noisy: Heightfield, speed_mm_s: float, seed: int = 0, profile: str = "sim",
             surface_params=None, lines: int = 3, **options) -> dict:
    """Render a raster of ``lines`` lines on ``noisy`` and score it against ``clean`` (dict of
    metrics).  The contact is the default one, its stiffness capped at the profile's maximum."""
    from devices.base import load_profile
    from palpation import metrics
    from palpation.render import RenderParams
    from palpation.simulate import simulate
    from palpation.surface import SurfaceParams

    params = surface_params or SurfaceParams()
    info = load_profile(profile)
    render = RenderParams(stiffness_n_per_m=min(RenderParams().stiffness_n_per_m, info.max_stiffness_n_per_m))
    options.setdefault("render_params", render)
    sim = simulate(noisy, "raster", speed_mm_s=speed_mm_s, seed=seed, lines=lines, profile=profile,
                   surface_params=params, **options)
    s = metrics.summarise(sim.trace, noisy, sim.scene, reference=clean, reference_name="clean",
                          tip_radius_m=params.tip_radius_m)
    nan = float("nan")
    return {"fidelity": s["texture_fidelity"] if s["texture_fidelity"] is not None else nan,
            "buzz_mn": (s["hf_force_rms_n"] or 0.0) * 1e3,
            "in_band_error_mn": (s["in_band_force_error_n"] or nan) * 1e3,
            "grid_band_mn": (s["grid_band_force_rms_n"] or 0.0) * 1e3,
            "step_mn": (s["max_force_step_sliding_n"] or 0.0) * 1e3}


def _surfaces(path: str | None, spacings_um: Sequence[float]) -> list[tuple[str, Heightfield, list[int]]]:
    """(label, clean heightfield, noise seeds) to benchmark."""
    if path:
        from depth.estimation.heightfield import load_heightfield

        return [(Path(path).name, load_heightfield(path), [1])]
    out = []
    for sp in spacings_um:
        out.append((f"tuning {sp:g} µm", generated_surface(sp * 1e-6), [1]))
        out.append((f"held-out {sp:g} µm", generated_surface(sp * 1e-6, held_out=True), [101, 102]))
    return out


def _job_cases(item) -> list[dict]:
    """The rows of one job of :func:`bench_noise`: a surface, seed, kind, level and speed (the
    clean level gives two rows: rendered blind and saying it is clean)."""
    (label, hf, seed, kind, level, speed), surface_params, passivity = item
    if level > 0:
        variants = [(kind, add_noise(hf, kind, level * 1e-6, seed))]
    else:  # the clean surface, blind and saying it is clean (z_std_m = 0)
        variants = [("none", hf), ("none, says clean",
                                   Heightfield(hf.z, hf.spacing_m, hf.metadata, z_std_m=np.zeros_like(hf.z)))]
    return [Case(label, hf.spacing_m[1] * 1e6, name, level, speed, seed,
                 **run_case(hf, surface, speed, seed=seed, surface_params=surface_params, passivity=passivity)).__dict__
            for name, surface in variants]


def bench_noise(heightfield: str | None, noises: Sequence[str], levels_um: Sequence[float],
                speeds_mm_s: Sequence[float], spacings_um: Sequence[float], profiles: Sequence[str] = (),
                progress: bool = True, surface_params=None, passivity: bool = True, workers: int = 1) -> dict:
    """Run the grid of cases (and the profile table); returns the JSON-friendly result.

    ``surface_params``: the rendering settings under test (default :class:`SurfaceParams`);
    ``passivity``: run the servo loop's passivity controller (default True); ``workers``: processes
    that run the cases (1: in this one; every case is seeded, so the rows do not depend on it)."""
    from tqdm import tqdm

    surfaces = _surfaces(heightfield, spacings_um)
    jobs = [(label, hf, seed, kind if level > 0 else "none", level, speed) for label, hf, seeds in surfaces
            for seed in seeds for kind in noises for level in levels_um for speed in speeds_mm_s
            if level > 0 or kind == noises[0]]  # the clean run once, not once per kind
    cases = []
    work = [(job, surface_params, passivity) for job in jobs]
    if workers > 1:  # the cases are independent and seeded: the same rows in the same order
        import multiprocessing

        # forkserver where the platform has it: no fork of a parent that may hold torch/OpenMP or tqdm threads
        method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        with multiprocessing.get_context(method).Pool(workers) as pool:
            for rows in tqdm(pool.imap(_job_cases, work), total=len(work), desc="bench-noise", disable=not progress):
                cases += rows
    else:
        for item in tqdm(work, desc="bench-noise", disable=not progress):
            cases += _job_cases(item)
    table = []
    hf = surfaces[0][1] if heightfield else generated_surface(PROFILE_SPACING_M)
    noisy = add_noise(hf, "correlated", 25e-6, 1)
    for name in profiles:
        for estimator, report_velocity in (("kalman (servo)", 0), ("low-pass (driver)", 1)):
            for label, surf in (("clean", hf), ("25 µm correlated", noisy)):
                m = run_case(hf, surf, 10.0, profile=name, report_velocity=report_velocity,
                             surface_params=surface_params, passivity=passivity)
                table.append({"profile": name, "velocity": estimator, "surface": label, **m})
    from palpation.velocity import velocity_errors

    velocity = [{"profile": name, **{f"{k}_mm_s": v * 1e3 for k, v in velocity_errors(name).items()}}
                for name in profiles]
    return {"cases": cases, "profiles": table, "velocity": velocity}


def _plot(cases: list[dict], path: Path) -> None:
    """Fidelity (top) and buzz (bottom) against the noise level, one column per grid spacing;
    a line per noise kind and speed (each starting at the clean surface rendered blind), solid
    for the tuning set, dashed for the held-out one (means over noise seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from depth.fileio import save_figure_png

    spacings = sorted({round(c["spacing_um"], 3) for c in cases})
    kinds = sorted({c["noise"] for c in cases if c["level_um"] > 0})
    speeds = sorted({c["speed_mm_s"] for c in cases})
    sets = sorted({c["surface"].split(" ")[0] for c in cases})
    fig, axes = plt.subplots(2, len(spacings), figsize=(4.2 * len(spacings) + 2.5, 7), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for col, sp in enumerate(spacings):
        for k, (kind, speed) in enumerate((kind, speed) for kind in kinds for speed in speeds):
            for surface_set in sets:
                rows = [c for c in cases if round(c["spacing_um"], 3) == sp and c["speed_mm_s"] == speed
                        and c["surface"].split(" ")[0] == surface_set
                        and (c["noise"] == kind or c["noise"] == "none")]
                levels = sorted({r["level_um"] for r in rows})
                if not levels:
                    continue
                fid = [np.nanmean([r["fidelity"] for r in rows if r["level_um"] == v]) for v in levels]
                buzz = [np.mean([r["buzz_mn"] for r in rows if r["level_um"] == v]) for v in levels]
                style = dict(color=colours[k % len(colours)], marker="o", ms=3,
                             ls="-" if surface_set == "tuning" else "--")
                label = f"{kind}, {speed:g} mm/s" if surface_set == sets[-1] else None
                axes[0, col].plot(levels, fid, label=label, **style)
                axes[1, col].plot(levels, buzz, **style)
        axes[0, col].set(title=f"{sp:g} µm grid", ylim=(0, 1), ylabel="fidelity vs the clean surface")
        axes[1, col].set(xlabel="added error, µm rms", ylabel="buzz, mN rms")
        axes[1, col].set_yscale("log")
        axes[0, col].axhline(0.75, color="grey", lw=0.8, ls=":")
        axes[1, col].axhline(1.0, color="grey", lw=0.8, ls=":")
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle("palpate bench-noise (solid: tuning set, dashed: held-out; dotted: fidelity 0.75, buzz 1 mN)")
    fig.tight_layout()
    save_figure_png(fig, path)
    plt.close(fig)


def _summary_rows(cases: list[dict]) -> list[list]:
    """Mean fidelity, buzz and in-band error per (set, spacing, noise, level, speed)."""
    groups: dict[tuple, list[dict]] = {}
    for c in cases:
        key = (c["surface"].split(" ")[0], round(c["spacing_um"], 3), c["noise"], c["level_um"], c["speed_mm_s"])
        groups.setdefault(key, []).append(c)
    return [[*key, len(rows), float(np.nanmean([r["fidelity"] for r in rows])),
             float(np.mean([r["buzz_mn"] for r in rows])), float(np.nanmean([r["in_band_error_mn"] for r in rows]))]
            for key, rows in sorted(groups.items())]


#: The issue's targets (fidelity at least, buzz at most, mN) per noise kind, at 10 mm/s.
TARGETS = {"correlated": (0.75, 1.0), "none, says clean": (0.9, None)}
#: Speed of the target rows, mm/s.
TARGET_SPEED_MM_S = 10.0
#: Level of the correlated-error target, µm rms.
TARGET_LEVEL_UM = 25.0


def target_rows(cases: list[dict], speeds_mm_s: Sequence[float] = (TARGET_SPEED_MM_S,)) -> list[dict]:
    """Per grid spacing and noise case of the issue's targets (25 µm correlated error; a clean
    surface that says it is clean; the clean surface rendered blind, no target), at each of
    ``speeds_mm_s`` (default :data:`TARGET_SPEED_MM_S`, where the targets are set): fidelity and
    buzz on the tuning and the held-out set (means over noise seeds) and whether the target's
    bounds held on each."""
    out = []
    spacings = sorted({round(c["spacing_um"], 3) for c in cases})
    for noise, level, sp, speed in ((noise, level, sp, speed) for noise, level in
                                    (("correlated", TARGET_LEVEL_UM), ("none, says clean", 0.0), ("none", 0.0))
                                    for sp in spacings for speed in speeds_mm_s):
        row: dict = {"case": f"{noise} {level:g} µm" if level else noise, "spacing_um": sp, "speed_mm_s": speed}
        min_fid, max_buzz = TARGETS.get(noise, (None, None))
        row["target"] = " and ".join(t for t in (f"fidelity >= {min_fid:g}" if min_fid else "",
                                                 f"buzz <= {max_buzz:g} mN" if max_buzz else "") if t) or "-"
        found = False
        for surface_set in ("tuning", "held-out"):
            sel = [c for c in cases if c["surface"].split(" ")[0] == surface_set and round(c["spacing_um"], 3) == sp
                   and c["noise"] == noise and c["level_um"] == level and c["speed_mm_s"] == speed]
            fid = float(np.nanmean([c["fidelity"] for c in sel])) if sel else float("nan")
            buzz = float(np.mean([c["buzz_mn"] for c in sel])) if sel else float("nan")
            met = None
            if sel and (min_fid or max_buzz):
                met = bool((min_fid is None or fid >= min_fid) and (max_buzz is None or buzz <= max_buzz))
            row.update({f"{surface_set}_fidelity": fid, f"{surface_set}_buzz_mn": buzz, f"{surface_set}_met": met})
            found = found or bool(sel)
        if found:
            out.append(row)
    return out


def _targets_markdown(rows: list[dict]) -> str:
    from depth.report import markdown_table

    def met(v):
        return "-" if v is None else ("met" if v else "**not met**")

    cols = ["case", "spacing_um", "speed_mm_s", "target", "tuning fidelity", "tuning buzz_mn", "tuning",
            "held-out fidelity", "held-out buzz_mn", "held-out"]
    return markdown_table(cols, [[r["case"], r["spacing_um"], r["speed_mm_s"], r["target"], r["tuning_fidelity"],
                                  r["tuning_buzz_mn"],
                                  met(r["tuning_met"]), r["held-out_fidelity"], r["held-out_buzz_mn"],
                                  met(r["held-out_met"])] for r in rows])


def _markdown(result: dict, bounds: dict, stem: str = "bench_noise") -> str:
    from depth.report import markdown_table

    cols = ["surface", "spacing_um", "noise", "level_um", "speed_mm_s", "seed", "fidelity", "buzz_mn",
            "in_band_error_mn", "grid_band_mn", "step_mn"]
    body = ["Raster strokes (3 lines over the central 70 % of the patch, 1 N, default rendering) on the clean surface and on "
            "noisy copies, scored against the clean surface: texture fidelity and in-band force error in "
            "0.3-5 cycles/mm on the skin, buzz above max(150 Hz, 1.5 x the band top at the stroke's speed), "
            "grid-band force between the two, the largest force step while sliding.",
            f"Rendering under test: {json.dumps(result.get('surface_params', {}))}.",
            "", f"![fidelity and buzz against noise level]({stem}.png)", ""]
    if result.get("targets"):
        body += ["## Against the issue's targets", "",
                 f"Rigid surface, the default sim profile, {TARGET_SPEED_MM_S:g} mm/s; means over noise seeds "
                 "(tuning: the set every default was chosen on; held-out: a skin variant and noise seeds no "
                 "parameter saw).", "", _targets_markdown(result["targets"])]
    if result.get("targets_per_speed"):
        body += ["### The same bounds at every speed", "",
                 "The targets are set at 10 mm/s; here their bounds are applied to every speed benchmarked "
                 "(at 5 mm/s the hand's tremor lies inside the texture band, at 40 mm/s the clean texture itself "
                 "puts several mN above the buzz cutoff).", "", _targets_markdown(result["targets_per_speed"])]
    body += ["## Summary (mean over noise seeds)", "",
            "`none`: the clean surface rendered blind (spectral noise estimate); `none, says clean`: the same "
            "file with `z_std_m` = 0.", "",
            markdown_table(["set", "spacing_um", "noise", "level_um", "speed_mm_s", "n", "fidelity", "buzz_mn",
                            "in_band_error_mn"], _summary_rows(result["cases"])),
            "", "## Every case", "",
            markdown_table(cols, [[c[k] for k in cols] for c in result["cases"]])]
    if result["profiles"]:
        pcols = ["profile", "velocity", "surface", "fidelity", "buzz_mn", "in_band_error_mn", "step_mn"]
        body += ["", "## Device profiles (10 mm/s, tuning surface at 80 µm unless --heightfield)", "",
                 markdown_table(pcols, [[r[k] for k in pcols] for r in result["profiles"]]),
                 "", "RMS velocity error (mm/s, device frame) of each estimator on the profile's simulated "
                 "encoder readings (free-air line at 40 mm/s, hand tremor): the driver-style low-pass, the servo "
                 "loop's Kalman filter, FOAW.", "",
                 markdown_table(["profile", "lowpass_mm_s", "kalman_mm_s", "foaw_mm_s"],
                                [[r["profile"], r["lowpass_mm_s"], r["kalman_mm_s"], r["foaw_mm_s"]]
                                 for r in result["velocity"]])]
    if bounds:
        body += ["", f"Bounds: {json.dumps(bounds)} -- {'held' if result['bounds_held'] else 'VIOLATED'} "
                     f"({result['violations']} case(s) outside)."]
    return "\n".join(body)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``palpate bench-noise``."""
    parser.add_argument("--heightfield", metavar="FILE.npz", default=None,
                        help="clean surface to test (default: generated skin, tuning and held-out sets)")
    parser.add_argument("--noise", nargs="+", choices=NOISE_KINDS, default=["correlated"],
                        help="kind(s) of added error (default correlated)")
    parser.add_argument("--levels-um", nargs="+", type=float, default=[0.0, 10.0, 25.0, 50.0],
                        help="rms error levels, µm (default 0 10 25 50)")
    parser.add_argument("--speeds-mm-s", nargs="+", type=float, default=[10.0], help="stroke speeds, mm/s (default 10)")
    parser.add_argument("--spacings-um", nargs="+", type=float, default=[80.0],
                        help="grid spacings of the generated surfaces, µm (default 80; ignored with --heightfield)")
    parser.add_argument("--profiles", nargs="*", default=[], help="device profiles for the per-profile table")
    parser.add_argument("--min-fidelity", type=float, default=None, help="exit 1 if any case's fidelity is lower")
    parser.add_argument("--max-buzz-mn", type=float, default=None, help="exit 1 if any case's buzz is higher (mN)")
    parser.add_argument("--tip-radius-um", type=float, default=None, help="rendering under test: tip radius, µm (default 50)")
    parser.add_argument("--denoise", choices=("wiener", "spectral", "global", "white", "none"), default="wiener",
                        help="rendering under test: noise rejection (default wiener)")
    parser.add_argument("--pilot", choices=("threshold", "learned"), default=None,
                        help="rendering under test: first stage of the wiener denoising: threshold (hard thresholding) or learned "
                             "(a small CNN trained on generated skin; loads torch); default: the surface's default")
    parser.add_argument("--passband-cyc-per-mm", type=float, default=5.0,
                        help="rendering under test: band limit on the skin, cycles/mm (default 5; 0: none)")
    parser.add_argument("--no-passivity", action="store_true",
                        help="rendering under test: without the servo loop's passivity controller")
    parser.add_argument("--out", default="bench-noise-out", metavar="DIR", help="output folder (default bench-noise-out/)")
    parser.add_argument("--report-name", default="bench_noise", help="file stem of the report (default bench_noise)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--jobs", type=int, default=1, help="processes that run the cases (default 1; same results)")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, write ``<report-name>.md/.json/.png`` into ``--out``; 1 if a bound broke."""
    import sys

    from depth.report import write_report
    from palpation.params import non_negative, positive

    for v in args.levels_um:
        non_negative("--levels-um", v, "µm")
    for v in args.speeds_mm_s:
        positive("--speeds-mm-s", v, "mm/s")
    for v in args.spacings_um:
        positive("--spacings-um", v, "µm")
    from devices.base import load_profile

    for name in args.profiles:
        load_profile(name)
    from palpation.surface import DEFAULT_TIP_RADIUS_M, SurfaceParams

    tip_um = DEFAULT_TIP_RADIUS_M * 1e6 if args.tip_radius_um is None else non_negative("--tip-radius-um", args.tip_radius_um, "µm")
    passband = non_negative("--passband-cyc-per-mm", args.passband_cyc_per_mm, "cycles/mm")
    params = SurfaceParams(tip_radius_m=tip_um * 1e-6, denoise=args.denoise, passband_cyc_per_mm=passband or None,
                           **({"pilot": args.pilot} if getattr(args, "pilot", None) else {}))
    result = bench_noise(args.heightfield, args.noise, args.levels_um, args.speeds_mm_s, args.spacings_um,
                         args.profiles, progress=not args.quiet, surface_params=params,
                         passivity=not args.no_passivity, workers=int(positive("--jobs", args.jobs, "processes")))
    result["surface_params"] = {**vars(params), "passivity": not args.no_passivity}
    bounds = {k: v for k, v in (("min_fidelity", args.min_fidelity), ("max_buzz_mn", args.max_buzz_mn)) if v is not None}
    bad = [c for c in result["cases"]
           if (args.min_fidelity is not None and not c["fidelity"] >= args.min_fidelity)
           or (args.max_buzz_mn is not None and not c["buzz_mn"] <= args.max_buzz_mn)]
    result.update(bounds=bounds, bounds_held=not bad, violations=len(bad),
                  targets=target_rows(result["cases"]) if not args.heightfield else [],
                  targets_per_speed=target_rows(result["cases"], sorted(set(args.speeds_mm_s)))
                  if not args.heightfield and len(set(args.speeds_mm_s)) > 1 else [])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = args.report_name
    _plot(result["cases"], out / f"{stem}.png")
    command = getattr(args, "command_line", None) or (
        "palpate bench-noise " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "palpate bench-noise")
    write_report(out / f"{stem}.md", "Force quality against surface noise (palpate bench-noise)",
                 _markdown(result, bounds, stem), result, command=command)
    for c in result["cases"]:
        print(f"{c['surface']:>18} {c['noise']:>10} {c['level_um']:5.1f} µm {c['speed_mm_s']:5.1f} mm/s seed {c['seed']:3d}: "
              f"fidelity {c['fidelity']:.3f}  buzz {c['buzz_mn']:.2f} mN  in-band error {c['in_band_error_mn']:.1f} mN")
    if bounds:
        print(f"bench-noise: bounds {'held' if not bad else 'VIOLATED'} ({len(bad)} of {len(result['cases'])} case(s) outside)")
    print(f"wrote {stem}.md, {stem}.json, {stem}.png to {out}/")
    return 1 if bad else 0
