"""Depth under real cameras and real light: the camera cases and the paired-lighting benchmark.

``palpate bench-depth --cases`` / ``python -m depth.bench.robust cases``: every method of
``--methods`` on every camera case of :mod:`depth.bench.cases` (diffuse light), tuned and
held-out sets; each case's error beside the ``equal`` case's (the target: within 20 %).

``palpate bench-depth --lighting`` / ``python -m depth.bench.robust lighting``: the same skin
under each light (camera ``vignetted``), the paper's claim measured: each light's MSE ratio to
diffuse light (target ≤ 1.5) and the RMS difference between the maps of two lights (target
≤ 0.04 px), tuned and held-out.

Both write a report through :func:`depth.report.write_report` (``depth_cases.md`` /
``depth_lighting.md`` and JSON beside) and a figure.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from depth.bench.cases import CAMERA_CASES, LIGHT_CASES, ORACLE_CASES, SETS, make_scene, scene_metrics
from depth.pipeline import estimate, preset
from depth.report import markdown_table, write_report

__all__ = ["run_method", "camera_benchmark", "lighting_benchmark", "lighting_summary", "main"]

#: Named variants of a preset, one switch off, so that what a mechanism does is measured in the same run.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "paper_no_shadow_fill": ("paper", {"shadow_fill": False}),
    # the CGAN output as the guide image of the cost-slice filter and texture mask (issue 11; not the default)
    "paper_guide_cgan": ("paper", {"guide": "cgan"}),
    # the CGAN's correction of the centre view applied to every view for matching, alone and with the guide
    "paper_normalise_cgan_shared": ("paper", {"normalise": "cgan_shared"}),
    "paper_chain_shared": ("paper", {"normalise": "cgan_shared", "guide": "cgan"}),
    # the flat-field's log-gain polynomial and passes (the default: a quartic, twice)
    "paper_flat_quadratic_once": ("paper", {"photometric_poly_degree": 2, "photometric_passes": 1}),
    # the detail-keeping refinement on the grey image's C_μ (Eq. 7's RGB SAD replaced by the grey difference)
    "paper_detail_luminance": ("paper", {"subpixel_detail_cost": "luminance"}),
    "paper_detail_c_mu": ("paper", {"subpixel_detail_cost": "c_mu"}),
    "paper_flat_quadratic_twice": ("paper", {"photometric_poly_degree": 2, "photometric_passes": 2}),
    "paper_flat_quartic_once": ("paper", {"photometric_poly_degree": 4, "photometric_passes": 1}),
    # round 5, the flash (depth.estimation.specular_pairs; run only where the views clip): the opposite-pair cost
    # where the centre view clips, a 0.3 share of it everywhere, and that with the clipped sub-label search
    "paper_pairs_saturated": ("paper", {"pair_saturated_weight": 1.0}),
    "paper_pairs": ("paper", {"pair_weight": 0.3, "pair_saturated_weight": 0.3}),
    "paper_flash_pairs": ("paper", {"pair_weight": 0.3, "pair_saturated_weight": 0.3,
                                    "subpixel_clipped_search_labels": 1}),
}
METHODS = ("paper", "fast", "plain_wta", "wta_mu1", "jeon", *VARIANTS)
DEFAULT_METHODS = ("paper", "fast", "plain_wta")
REPORTS_DIR = Path("assets/docs/reports")


def run_method(lf, method: str, **overrides) -> tuple[np.ndarray, dict[str, Any]]:
    """One estimate and its metrics (with time) against the light field's ground truth.

    ``method``: a preset of :data:`depth.pipeline.PRESETS` or one of :data:`VARIANTS`.
    """
    import warnings

    from depth.pipeline import DepthWarning

    if method in VARIANTS:
        method, switched = VARIANTS[method]
        overrides = {**switched, **overrides}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DepthWarning)
        disparity, _, diag = estimate(lf, preset(method, **overrides), track_memory=False)
    metrics = scene_metrics(disparity, lf.ground_truth, float(lf.metadata["depth_per_disparity_m"]))
    metrics["time_s"] = diag["total_time_s"]
    return disparity, metrics


def _bar(total: int, desc: str, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, disable=quiet, unit="run")


def camera_benchmark(methods: Sequence[str] = DEFAULT_METHODS, cases: Sequence[str] = CAMERA_CASES,
                     sets: Sequence[str] = tuple(SETS), size: int = 128, seeds_per_set: int = 2,
                     quiet: bool = False) -> dict[str, Any]:
    """Rows (set, seed, case, method, metrics) and means per (set, case, method)."""
    rows = []
    bar = _bar(len(sets) * seeds_per_set * len(cases) * len(methods), "depth cases", quiet)
    for which in sets:
        for seed in SETS[which][:seeds_per_set]:
            for case in cases:
                lf = make_scene(which, seed, case, "diffuse", size)
                for method in methods:
                    bar.set_postfix_str(f"{which} {seed} {case} {method}")
                    _, metrics = run_method(lf, method)
                    rows.append({"set": which, "seed": seed, "case": case, "method": method, **metrics})
                    bar.update()
    bar.close()
    return {"size_px": size, "rows": rows, "summary": _means(rows, ("set", "case", "method"))}


def _means(rows: list[dict], keys: tuple[str, ...]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row)
    metrics = [k for k in rows[0] if isinstance(rows[0][k], float)] if rows else []
    return [{**dict(zip(keys, key)), **{m: float(np.mean([r[m] for r in group])) for m in metrics}}
            for key, group in groups.items()]


def lighting_benchmark(methods: Sequence[str] = DEFAULT_METHODS, lights: Sequence[str] = LIGHT_CASES,
                       sets: Sequence[str] = tuple(SETS), size: int = 128, seeds_per_set: int = 2,
                       case: str = "vignetted", quiet: bool = False) -> dict[str, Any]:
    """Per (set, seed, method): each light's metrics, MSE ratio to diffuse, RMS map differences."""
    rows = []
    bar = _bar(len(sets) * seeds_per_set * len(lights) * len(methods), "depth lighting", quiet)
    for which in sets:
        for seed in SETS[which][:seeds_per_set]:
            scenes = {light: make_scene(which, seed, case, light, size) for light in lights}
            for method in methods:
                maps, metrics = {}, {}
                for light, lf in scenes.items():
                    bar.set_postfix_str(f"{which} {seed} {light} {method}")
                    maps[light], metrics[light] = run_method(lf, method)
                    bar.update()
                rows.append({"set": which, "seed": seed, "method": method,
                             **lighting_summary(maps, metrics)})
    bar.close()
    return {"size_px": size, "camera_case": case, "rows": rows}


def lighting_summary(maps: dict[str, np.ndarray], metrics: dict[str, dict[str, float]],
                     border: int = 15) -> dict[str, Any]:
    """Each light's metrics and MSE ratio to ``diffuse``, and the RMS difference (px) of every pair of maps."""
    inner = (slice(border, -border), slice(border, -border))
    out: dict[str, Any] = {"lights": metrics, "mse_ratio_to_diffuse": {}, "map_rms_diff_px": {}}
    if "diffuse" in metrics:
        base = max(metrics["diffuse"]["mse_x100"], 1e-12)
        out["mse_ratio_to_diffuse"] = {k: m["mse_x100"] / base for k, m in metrics.items() if k != "diffuse"}
    for a, b in itertools.combinations(maps, 2):
        diff = (maps[a] - maps[b])[inner]
        out["map_rms_diff_px"][f"{a}-{b}"] = float(np.sqrt(np.mean(diff**2)))
    return out


def _cases_markdown(result: dict[str, Any]) -> str:
    lines = [f"Scenes of {result['size_px']}² px, 9x9 views, diffuse light, means over seeds; 15 px border "
             "excluded.  `vs equal` is the case's MSE×100 over the same method's in the `equal` case "
             "(target ≤ 1.2).", ""]
    summary = result["summary"]
    equal = {(r["set"], r["method"]): r["mse_x100"] for r in summary if r["case"] == "equal"}
    for which in dict.fromkeys(r["set"] for r in summary):
        lines += [f"## {which.replace('_', '-')} set", ""]
        table = []
        for r in (r for r in summary if r["set"] == which):
            ref = equal.get((which, r["method"]))
            table.append([r["case"], r["method"], r["mse_x100"], r["badpix_007"], r["badpix_003"],
                          r["height_rms_um"], r["wrinkle_corr_4px"], r["wrinkle_depth_4px"],
                          None if not ref else r["mse_x100"] / ref, r["time_s"]])
        lines.append(markdown_table(["case", "method", "MSE×100", "BadPix(0.07)", "BadPix(0.03)", "height RMS (µm)",
                                     "wrinkle corr (4 px)", "wrinkle depth (4 px)", "vs equal", "time (s)"], table))
    return "\n".join(lines)


def _lighting_markdown(result: dict[str, Any]) -> str:
    lines = [f"The same skin under each light, camera case `{result['camera_case']}`, {result['size_px']}² px, "
             "9x9 views; means over seeds.  Targets: MSE ratio to diffuse ≤ 1.5, RMS difference between the "
             "maps of two lights ≤ 0.04 px.", ""]
    rows = result["rows"]
    for which in dict.fromkeys(r["set"] for r in rows):
        lines += [f"## {which.replace('_', '-')} set", ""]
        sel = [r for r in rows if r["set"] == which]
        methods = list(dict.fromkeys(r["method"] for r in sel))
        lights = list(sel[0]["lights"])
        table = []
        for method in methods:
            mrows = [r for r in sel if r["method"] == method]
            for light in lights:
                mean = {k: float(np.mean([r["lights"][light][k] for r in mrows]))
                        for k in ("mse_x100", "badpix_007", "height_rms_um", "wrinkle_corr_4px", "wrinkle_depth_4px")}
                ratio = None if light == "diffuse" else float(np.mean([r["mse_ratio_to_diffuse"][light] for r in mrows]))
                pair = f"diffuse-{light}"
                diff = None if light == "diffuse" else float(np.mean([r["map_rms_diff_px"][pair] for r in mrows]))
                table.append([method, light, mean["mse_x100"], mean["badpix_007"], mean["height_rms_um"],
                              mean["wrinkle_corr_4px"], mean["wrinkle_depth_4px"], ratio, diff])
        lines.append(markdown_table(["method", "light", "MSE×100", "BadPix(0.07)", "height RMS (µm)",
                                     "wrinkle corr (4 px)", "wrinkle depth (4 px)", "MSE ratio to diffuse",
                                     "RMS diff to diffuse map (px)"],
                                    table))
        worst = {method: max(r["map_rms_diff_px"].values()) for method in methods
                 for r in sel if r["method"] == method}
        lines.append("Largest RMS difference between the maps of any two lights (px): "
                     + ", ".join(f"{m} {v:.4f}" for m, v in worst.items()) + "\n")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), choices=METHODS)
    parser.add_argument("--robust-size", type=int, default=128, help="view size (px) of the scenes")
    parser.add_argument("--seeds-per-set", type=int, default=2, choices=(1, 2, 3))
    parser.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    parser.add_argument("--cases", nargs="+", default=list(CAMERA_CASES), choices=[*CAMERA_CASES, *ORACLE_CASES],
                        help="camera cases of `cases` (equal first: the others are reported against it)")


def run_cases(args: argparse.Namespace, out_dir: Path) -> Path:
    cases = list(getattr(args, "cases", CAMERA_CASES))
    if "equal" not in cases:
        raise SystemExit("depth.bench.robust cases: --cases needs 'equal' (the others are reported against it)")
    result = camera_benchmark(args.methods, cases, args.sets, args.robust_size, args.seeds_per_set,
                              getattr(args, "quiet", False))
    path, _ = write_report(out_dir / "depth_cases.md", "Depth under camera effects (issue 10)",
                           _cases_markdown(result), result, command=getattr(args, "command", None))
    print(path.read_text())
    return path


def run_lighting(args: argparse.Namespace, out_dir: Path) -> Path:
    result = lighting_benchmark(args.methods, LIGHT_CASES, args.sets, args.robust_size, args.seeds_per_set,
                                quiet=getattr(args, "quiet", False))
    path, _ = write_report(out_dir / "depth_lighting.md", "Paired-lighting depth benchmark (issue 10)",
                           _lighting_markdown(result), result, command=getattr(args, "command", None))
    print(path.read_text())
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m depth.bench.robust {cases,lighting}``."""
    parser = argparse.ArgumentParser(prog="python -m depth.bench.robust", description=__doc__.split("\n")[0])
    parser.add_argument("which", choices=("cases", "lighting"))
    parser.add_argument("--out-dir", type=Path, default=REPORTS_DIR)
    parser.add_argument("--quiet", action="store_true")
    add_arguments(parser)
    args = parser.parse_args(argv)
    args.command = "python -m depth.bench.robust " + " ".join(sys.argv[1:] if argv is None else argv)
    (run_cases if args.which == "cases" else run_lighting)(args, args.out_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
