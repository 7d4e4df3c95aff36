"""Photometric invariance measured: the flat-field alternatives, and "equal views, equal map".

``python -m depth.bench.photometric [--lytro]``

1. **Alternatives** (:data:`depth.estimation.photometric.FLAT_FIELD_MODES`) inside the paper
   pipeline on the camera cases of :mod:`depth.bench.cases` (diffuse light), tuned and
   held-out: ``none`` (the costs as published), ``gain`` (one gain per view and channel),
   ``lowpass_naive`` (ratio of low-passes, no alignment), ``lowpass`` (the same after
   bringing each view into register with the coarse sweep's map), ``poly`` (a polynomial fitted
   to the aligned log ratio, the pipeline's degree and passes; the default).
2. **The real Lytro scene** ``scene_2067_9x9`` (devignetted, disparities up to 2 px; no ground
   truth), ``--lytro``: today's map (the configuration of main before issue 10: Eq. 5 phase shift,
   no flat-fielding, τ = 0.5, the raising hole fill, range -1...2.5 px over 36 labels, as in the
   README) against the same configuration with the parallax-aware flat-field, and against the
   default of issue 10's first round (no ZNCC term) and the new default (with the same range, and
   with the range of the coarse sweep).  Agreement:
   Spearman rank correlation, median and 95th percentile of the absolute difference (px).
   The published learning-based estimate that issue 10 compares with is not in
   ``../shared/data``, so agreement with it cannot be re-measured here.

Reports: ``assets/docs/reports/depth_photometric.md`` and ``depth_lytro_equal_views.md`` (+ JSON).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from depth.bench.cases import SETS, make_scene
from depth.bench.robust import run_method
from depth.estimation.photometric import FLAT_FIELD_MODES
from depth.report import markdown_table, write_report

__all__ = ["alternatives", "lytro_check", "TODAY", "main"]

CASES = ("equal", "gain", "vignetted", "devignetted")
#: The paper preset of main before issue 10, in this code's terms.
TODAY = {"photometric": "none", "shift_method": "phase", "tau_from_noise": False, "sample_weights": False,
         "noise_weights": False, "zncc_weight": 0.0, "range_min_pad_px": 0.08, "gc_cycles": 2,
         "hole_fill_mode": "raise", "exclude_bad_views": False, "shadow_fill": False}
LYTRO_RANGE = {"disp_min": -1.0, "disp_max": 2.5, "n_labels": 36}
#: The default of issue 10's first round (no ZNCC term), in this code's terms.
ROUND1 = {"zncc_weight": 0.0, "range_min_pad_px": 0.08, "shadow_fill": False}


def alternatives(size: int = 96, quiet: bool = False) -> list[dict[str, Any]]:
    """One row per (set, case, mode): the paper pipeline's metrics with that flat-field mode."""
    from tqdm import tqdm

    rows = []
    jobs = [(which, SETS[which][0], case) for which in SETS for case in CASES]
    bar = tqdm(total=len(jobs) * len(FLAT_FIELD_MODES), desc="photometric modes", disable=quiet)
    for which, seed, case in jobs:
        lf = make_scene(which, seed, case, "diffuse", size)
        for mode in FLAT_FIELD_MODES:
            _, metrics = run_method(lf, "paper", photometric=mode)
            rows.append({"set": which, "seed": seed, "case": case, "mode": mode, **metrics})
            bar.update()
    bar.close()
    return rows


def _agreement(a: np.ndarray, b: np.ndarray, border: int = 15) -> dict[str, float]:
    from scipy.stats import spearmanr

    inner = (slice(border, -border), slice(border, -border))
    diff = np.abs(a - b)[inner]
    return {"spearman": float(spearmanr(a[inner].ravel(), b[inner].ravel())[0]),
            "median_abs_diff_px": float(np.median(diff)), "p95_abs_diff_px": float(np.percentile(diff, 95)),
            "identical": bool(np.array_equal(a, b))}


def lytro_check(path: Path, reference: Path | None = None) -> dict[str, Any]:
    """Maps of the Lytro scene under today's and the new configurations, and their agreement."""
    import warnings

    from depth.estimation.heightfield import load_heightfield_arrays
    from depth.lightfield.read import read_lightfield
    from depth.pipeline import DepthWarning, estimate, preset

    lf = read_lightfield(path)
    runs = {"today": {**TODAY, **LYTRO_RANGE},
            "today + flat-field (poly)": {**TODAY, **LYTRO_RANGE, "photometric": "poly"},
            "round-1 default, swept range": dict(ROUND1),
            "new default, same range": dict(LYTRO_RANGE),
            "new default, swept range": {},
            "new default without the shadow fill": {"shadow_fill": False}}
    maps, info = {}, {}
    for name, overrides in runs.items():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DepthWarning)
            maps[name], _, diag = estimate(lf, preset("paper", **overrides), track_memory=False)
        info[name] = {"time_s": diag["total_time_s"], "cpu_s": diag["total_cpu_s"], "range_px": [diag["disp_min"], diag["disp_max"]],
                      "n_labels": diag["n_labels"], "range_source": diag["range_source"],
                      "excluded_views": diag.get("excluded_views", {}), "warnings": [str(w.message) for w in caught],
                      "photometric": diag.get("photometric"),
                      "shadow_low_share": diag.get("shadow", {}).get("low_share", 0.0)}
    out: dict[str, Any] = {"runs": info, "agreement_with_today": {k: _agreement(maps["today"], m)
                                                                  for k, m in maps.items() if k != "today"},
                           "new_vs_round1": _agreement(maps["round-1 default, swept range"],
                                                       maps["new default, swept range"]),
                           "shadow_fill_vs_off": _agreement(maps["new default without the shadow fill"],
                                                            maps["new default, swept range"])}
    if reference is not None:  # the map main's own code wrote, to show that "today" is today's
        _, extra = load_heightfield_arrays(reference)
        out["today_vs_main_output"] = _agreement(extra["disparity"], maps["today"])
    return out


def _markdown(result: dict[str, Any]) -> str:
    lines = []
    rows = result.get("alternatives")
    if rows:
        lines += ["## Flat-field alternatives in the paper pipeline", "",
                  f"Scenes of {result['size_px']}² px, 9x9 views, diffuse light, first seed of each set; MSE×100 / "
                  "BadPix(0.07) / wrinkle correlation (4 px).", ""]
        for which in SETS:
            table = []
            for case in CASES:
                cells = [case]
                for mode in FLAT_FIELD_MODES:
                    r = next(r for r in rows if r["set"] == which and r["case"] == case and r["mode"] == mode)
                    cells.append(f"{r['mse_x100']:.4f} / {r['badpix_007']:.3f} / {r['wrinkle_corr_4px']:.2f}")
                table.append(cells)
            lines += [f"### {which.replace('_', '-')} set", "", markdown_table(["case", *FLAT_FIELD_MODES], table)]
    lytro = result.get("lytro")
    if lytro:
        lines += ["## Real Lytro scene 2067 (equal views, equal map?)", "",
                  "Agreement of each map with today's map (15 px border excluded):", ""]
        table = [[name, a["spearman"], a["median_abs_diff_px"], a["p95_abs_diff_px"], a["identical"],
                  lytro["runs"][name]["time_s"], lytro["runs"][name]["cpu_s"],
                  f"{lytro['runs'][name]['range_px'][0]:.2f}…"
                  f"{lytro['runs'][name]['range_px'][1]:.2f} ({lytro['runs'][name]['n_labels']})"]
                 for name, a in lytro["agreement_with_today"].items()]
        lines.append(markdown_table(["configuration", "Spearman ρ", "median |Δd| (px)", "95th pct |Δd| (px)",
                                     "bit-identical", "time (s)", "CPU (s)", "range (labels)"], table, 4))
        lines.append(f"Today's map here: {lytro['runs']['today']['time_s']:.1f} s ({lytro['runs']['today']['cpu_s']:.1f} s "
                     "of CPU, all threads; wall times are the loaded machine's).")
        if "new_vs_round1" in lytro:
            lines.append(_agreement_sentence("New default against the round-1 default (both with the swept range)",
                                    lytro["new_vs_round1"]) + ".")
        if "shadow_fill_vs_off" in lytro:
            low = lytro["runs"]["new default, swept range"].get("shadow_low_share", 0.0)
            lines.append(_agreement_sentence("New default with the shadow fill against the same without it",
                                    lytro["shadow_fill_vs_off"], identical=True)
                         + f"; shadow mask: {low:.4f} of the pixels below weight 0.5.")
        if "today_vs_main_output" in lytro:
            lines.append(_agreement_sentence("Today's configuration in this code against the map main's code wrote",
                                    lytro["today_vs_main_output"], p95=False, identical=True) + ".")
        lines.append("")
    return "\n".join(lines)


def _agreement_sentence(label: str, a: dict, p95: bool = True, identical: bool = False) -> str:
    """One sentence of two maps' agreement (Spearman ρ, median and 95th-percentile |Δd| in px)."""
    parts = [f"Spearman {a['spearman']:.4f}", f"median |Δd| {a['median_abs_diff_px']:.2e} px"]
    if p95:
        parts.append(f"95th percentile {a['p95_abs_diff_px']:.2e} px")
    if identical:
        parts.append(f"bit-identical {a['identical']}")
    return f"{label}: " + ", ".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m depth.bench.photometric", description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--lytro", type=Path, nargs="?", const=Path("../shared/data/lytro/scene_2067_9x9"),
                        default=None, help="also check the real Lytro scene (folder)")
    parser.add_argument("--lytro-reference", type=Path, default=None,
                        help="heightfield .npz that main's code wrote for the scene (today's map)")
    parser.add_argument("--no-alternatives", action="store_true")
    parser.add_argument("--out-dir", type=Path, default=Path("assets/docs/reports"))
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    if not args.no_alternatives:
        result: dict[str, Any] = {"size_px": args.size, "alternatives": alternatives(args.size, args.quiet)}
        path, _ = write_report(args.out_dir / "depth_photometric.md", "Flat-field alternatives (issue 10)",
                               _markdown(result), result,
                               command="python -m depth.bench.photometric " + " ".join(sys.argv[1:] if argv is None else argv))
        print(path.read_text())
    if args.lytro is not None:
        result = {"lytro": lytro_check(args.lytro, args.lytro_reference)}
        path, _ = write_report(args.out_dir / "depth_lytro_equal_views.md",
                               "Equal views, equal map: the real Lytro scene (issue 10)", _markdown(result), result,
                               command="python -m depth.bench.photometric " + " ".join(sys.argv[1:] if argv is None else argv))
        print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
