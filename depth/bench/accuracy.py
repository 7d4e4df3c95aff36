"""Depth benchmark: the methods on a fixed set of generated skin light fields, two lights.

Methods (``depth.pipeline.PRESETS``):

* ``plain_wta`` - the plain reference of issue 10: mean over views of SAD + gradient cost,
  7x7 box aggregation, winner takes all over 33 labels in -1...1 px, parabola sub-label;
* ``wta_mu1`` - winner-takes-all on C_μ1 (Eq. 6) alone: no filtering, no optimisation;
* ``jeon`` - a Jeon-et-al.-style baseline: SAD + absolute gradient difference, guided filter
  (r = 5, ε = 1e-4), 100 labels, graph cuts with a truncated linear smoothness term, weighted
  median filter, parabola sub-labels;
* ``paper`` - the full pipeline of Ko et al. (Eq. 5-12 and the hole filling of Sec. 3.4.2);
* ``fast`` - the same with bilinear shifts and only the inner 5×5 views (about 4x less work).

Scenes: :func:`depth.bench.cases.make_scene` (the one camera model: Lytro parallax, moving
vignetting, ±5 % exposure; tuned set) with seeds ``seeds`` under ``diffuse`` and ``grazing``
light (9×9 views of ``size``² px; the skin spans a few tenths of a pixel).  Metrics
(:func:`depth.bench.cases.scene_metrics`): MSE×100, BadPix(0.07), BadPix(0.03), wrinkle
fidelity (3 px) and correlation (4 px, issue 10), height error in µm, and time / peak memory
per stage.  Optionally: one Lytro-sized run (9×9 views of 380²) per shift method, and the
agreement and cost of the shift functions.

Run ``python -m depth.bench.accuracy`` or ``palpate bench-depth``; writes ``depth_bench.md``,
``depth_bench.json`` and ``depth_bench.png`` (disparity maps of the first seed).
``palpate bench-depth --cases`` / ``--lighting`` run :mod:`depth.bench.robust` instead (camera
cases; the paired-lighting benchmark).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from depth.fileio import atomic_save_bytes
from depth.report import command_line, machine_facts, write_report
from depth.bench.cases import make_scene, scene_metrics
from depth.pipeline import estimate, preset
from depth.estimation.shift import PhaseShifter, interp_shift

__all__ = ["run_benchmark", "shift_agreement", "lytro_timing", "to_markdown", "main"]

METHODS = ("plain_wta", "wta_mu1", "jeon", "paper", "fast")
LIGHTS = ("diffuse", "grazing")


def shift_agreement(size: int = 380, repeats: int = 20, seed: int = 0) -> dict[str, Any]:
    """Max / RMS difference of the interpolating shifts from Eq. 5's phase shift, and ms per shift."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    img = ndimage.gaussian_filter(rng.random((size, size)), 1.0).astype(np.float32)
    img = (img - img.min()) / np.ptp(img)
    shifts = rng.uniform(-4, 4, (repeats, 2))
    out: dict[str, Any] = {"image_px": size, "content": "Gaussian-smoothed noise (sigma 1 px), range 1"}
    start = time.perf_counter()
    shifter = PhaseShifter(img, 4.0)
    reference = [shifter.shift(dy, dx) for dy, dx in shifts]
    out["phase_ms_per_shift"] = 1e3 * (time.perf_counter() - start) / repeats
    inner = (slice(8, -8), slice(8, -8))
    for order in ("cubic", "linear"):
        start = time.perf_counter()
        results = [interp_shift(img, dy, dx, order) for dy, dx in shifts]
        out[f"{order}_ms_per_shift"] = 1e3 * (time.perf_counter() - start) / repeats
        diffs = np.stack([(r - p)[inner] for r, p in zip(results, reference)])
        out[f"{order}_max_diff"] = float(np.abs(diffs).max())
        out[f"{order}_rms_diff"] = float(np.sqrt(np.mean(diffs**2)))
    return out


def _run_method(lf, method: str, maps: dict | None = None, **overrides) -> dict[str, Any]:
    disparity, _, diag = estimate(lf, preset(method, **overrides))
    if maps is not None:
        maps[method] = disparity
    result = scene_metrics(disparity, lf.ground_truth, float(lf.metadata["depth_per_disparity_m"]))
    result["stages"] = diag["stages"]
    result["total_time_s"] = diag["total_time_s"]
    result["total_cpu_s"] = diag["total_cpu_s"]
    return result


def save_figure(examples: dict[str, dict[str, np.ndarray]], path: Path) -> Path:
    """PNG: per light, the centre view, the truth and each method's disparity (same colour scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    lights = list(examples)
    columns = list(examples[lights[0]])
    fig, axes = plt.subplots(len(lights), len(columns), figsize=(2.6 * len(columns), 2.7 * len(lights)),
                             squeeze=False, constrained_layout=True)
    for i, light in enumerate(lights):
        truth = examples[light]["truth"]
        lo, hi = float(truth.min()), float(truth.max())
        for j, name in enumerate(columns):
            ax = axes[i, j]
            image = examples[light][name]
            if image.ndim == 3:
                ax.imshow(np.clip(image, 0, 1))
            else:
                ax.imshow(image, cmap="magma", vmin=lo, vmax=hi)
            ax.set_title(f"{light}: {name}" if j == 0 else name, fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    atomic_save_bytes(path, buffer.getvalue())
    return path


def run_benchmark(size: int = 160, seeds: Sequence[int] = (1, 2), methods: Sequence[str] = METHODS,
                  n_views: int = 9, progress: bool = True) -> dict[str, Any]:
    """Every method on every (seed, light) scene; returns a JSON-ready dict."""
    from tqdm import tqdm

    scenes = [(seed, light) for seed in seeds for light in LIGHTS]
    rows = []
    examples: dict[str, dict[str, np.ndarray]] = {}
    bar = tqdm(total=len(scenes) * len(methods), desc="bench-depth", disable=not progress, unit="run")
    for seed, light in scenes:
        lf = make_scene("tuned", seed, "vignetted", light, size, n_views)
        maps = None
        if seed == seeds[0]:
            maps = examples[light] = {"centre view": lf.centre_view, "truth": lf.ground_truth}
        for method in methods:
            bar.set_postfix_str(f"{light} seed {seed} {method}")
            rows.append({"seed": seed, "light": light, "method": method, **_run_method(lf, method, maps)})
            bar.update()
    bar.close()
    summary: dict[str, dict[str, dict[str, float]]] = {}
    for light in LIGHTS:
        summary[light] = {}
        for method in methods:
            sel = [r for r in rows if r["light"] == light and r["method"] == method]
            summary[light][method] = {k: float(np.mean([r[k] for r in sel]))
                                      for k in ("mse_x100", "badpix_007", "badpix_003", "wrinkle_fidelity",
                                                "wrinkle_corr_4px", "height_rms_um", "total_time_s", "total_cpu_s")}
    return {"size_px": size, "n_views": n_views, "seeds": list(seeds), "rows": rows, "summary": summary,
            "examples": examples}


LYTRO_RUNS = {"paper (auto shift, the default)": ("paper", {}),
              "paper, cubic shift": ("paper", {"shift_method": "cubic"}),
              "paper, round-1 default of issue 10 (no ZNCC term)": ("paper", {"zncc_weight": 0.0,
                                                                             "range_min_pad_px": 0.08,
                                                                             "shadow_fill": False}),
              "paper as before issue 10 (phase, no flat-field, given range)": ("paper", {
                  "shift_method": "phase", "photometric": "none", "tau_from_noise": False, "hole_fill_mode": "raise",
                  "zncc_weight": 0.0, "gc_cycles": 2, "disp_min": -0.3, "disp_max": 0.3, "shadow_fill": False}),
              "fast (inner 5x5 views)": ("fast", {})}


def lytro_timing(size: int = 380) -> dict[str, Any]:
    """Time and peak memory per stage on a 9×9 × size² skin light field (see :data:`LYTRO_RUNS`)."""
    lf = make_scene("tuned", 7, "vignetted", "diffuse", size)
    out = {name: _run_method(lf, method, **overrides) for name, (method, overrides) in LYTRO_RUNS.items()}
    return {"size_px": size, "n_views": 9, "runs": out}


def _fmt_stages(stages: dict[str, dict[str, float]]) -> str:
    return ", ".join(f"{k} {v['time_s']:.2f} s (CPU {v['cpu_s']:.2f} s) / {v.get('peak_mib', 0):.0f} MiB"
                     for k, v in stages.items())


def to_markdown(report: dict[str, Any]) -> str:
    """The report as Markdown tables."""
    lines = ["Wall times depend on what else the machine runs; CPU is the process time of all threads.", ""]
    bench = report.get("benchmark")
    if bench:
        lines += [f"Generated skin light fields: {bench['n_views']}x{bench['n_views']} views of "
                  f"{bench['size_px']}x{bench['size_px']} px, seeds {bench['seeds']}; "
                  "metrics inside a 15 px border, means over seeds.", ""]
        for light, methods in bench["summary"].items():
            lines += [f"## {light} light", "",
                      "| method | MSE×100 | BadPix(0.07) | BadPix(0.03) | height RMS (µm) | wrinkle corr (4 px) | "
                      "wall (s) | CPU (s) |",
                      "|---|---|---|---|---|---|---|---|"]
            for method, m in methods.items():
                lines.append(f"| {method} | {m['mse_x100']:.4f} | {m['badpix_007']:.3f} | "
                             f"{m['badpix_003']:.3f} | {m['height_rms_um']:.1f} | {m['wrinkle_corr_4px']:.3f} | "
                             f"{m['total_time_s']:.2f} | {m['total_cpu_s']:.2f} |")
            lines.append("")
        lines += ["## Time and peak memory per stage (first seed)", ""]
        for row in bench["rows"]:
            if row["seed"] == bench["seeds"][0]:
                lines.append(f"- {row['light']} / {row['method']}: {_fmt_stages(row['stages'])}")
        lines.append("")
    lytro = report.get("lytro")
    if lytro:
        lines += [f"## Lytro-sized light field ({lytro['n_views']}x{lytro['n_views']} views of "
                  f"{lytro['size_px']}x{lytro['size_px']} px), paper pipeline", "",
                  "| configuration | wall (s) | CPU (s) | MSE×100 | BadPix(0.07) | stages (wall, CPU / peak traced memory) |",
                  "|---|---|---|---|---|---|"]
        for method, r in lytro["runs"].items():
            lines.append(f"| {method} | {r['total_time_s']:.1f} | {r['total_cpu_s']:.1f} | {r['mse_x100']:.3f} | "
                         f"{r['badpix_007']:.3f} | {_fmt_stages(r['stages'])} |")
        lines.append("")
    shift = report.get("shift")
    if shift:
        lines += [f"## Shift functions ({shift['image_px']}² px, {shift['content']})", "",
                  "| method | ms per shift | max diff from phase | RMS diff from phase |", "|---|---|---|---|",
                  f"| phase (Eq. 5) | {shift['phase_ms_per_shift']:.2f} | - | - |"]
        for order in ("cubic", "linear"):
            lines.append(f"| {order} | {shift[f'{order}_ms_per_shift']:.2f} | {shift[f'{order}_max_diff']:.4f} | "
                         f"{shift[f'{order}_rms_diff']:.4f} |")
        lines.append("")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the benchmark (shared with ``palpate bench-depth``)."""
    parser.add_argument("--size", type=int, default=160, help="view size in px of the benchmark scenes")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="scene seeds")
    parser.add_argument("--views", type=int, default=9, help="views per angular dimension (odd)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--lytro", action="store_true", help="also time a 9x9x380x380 light field")
    parser.add_argument("--no-shift", action="store_true", help="skip the shift-function comparison")
    parser.add_argument("--out-dir", type=Path, default=Path("."), help="where depth_bench.md/.json go")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--cases", action="store_true",
                        help="camera cases (equal, gain, vignetted, devignetted, lenslet), tuned and held-out")
    parser.add_argument("--lighting", action="store_true",
                        help="paired-lighting benchmark: the same skin under each light, tuned and held-out")
    parser.add_argument("--robust-size", type=int, default=128, help="view size of the --cases/--lighting scenes")
    parser.add_argument("--seeds-per-set", type=int, default=2, choices=(1, 2))
    parser.add_argument("--sets", nargs="+", default=["tuned", "held_out"], choices=["tuned", "held_out"])


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the Markdown, write ``depth_bench.md`` and ``depth_bench.json``."""
    from depth.estimation.allocator import tune_malloc

    tune_malloc()  # as `palpate depth` does (only with PALPATE_MALLOC_TUNING=1)
    command = getattr(args, "command_line", None) or command_line("python -m depth.bench.accuracy", None)
    if args.cases or args.lighting:
        from depth.bench import robust

        args.command = command
        if args.methods == list(METHODS):
            args.methods = list(robust.DEFAULT_METHODS)
        if args.cases:
            robust.run_cases(args, args.out_dir)
        if args.lighting:
            robust.run_lighting(args, args.out_dir)
        return 0
    if args.size < 48:
        raise ValueError(f"--size must be at least 48 px (a 15 px border is excluded), got {args.size}")
    facts = machine_facts(at_start=True)  # taken at the start: the load average before the run
    report: dict[str, Any] = {}
    if not args.no_shift:
        report["shift"] = shift_agreement()
    report["benchmark"] = run_benchmark(args.size, args.seeds, args.methods, args.views,
                                        progress=not args.quiet)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    save_figure(report["benchmark"].pop("examples"), args.out_dir / "depth_bench.png")
    if args.lytro:
        report["lytro"] = lytro_timing()
    body = to_markdown(report)
    print(body)
    md, js = write_report(args.out_dir / "depth_bench.md", "Depth benchmark", body, report, command=command,
                          facts=facts)
    print(f"saved {md} and {js}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m depth.bench.accuracy``."""
    parser = argparse.ArgumentParser(prog="python -m depth.bench.accuracy", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
