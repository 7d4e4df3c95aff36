"""The robust-cost choices of round 3 (cast shadows, flash sheen), measured on the tuned set only.

``python -m depth.bench.robust_choices``: the ``paper`` pipeline with one switch changed at a
time, on the *tuned* scenes of :mod:`depth.bench.cases` (seeds 1-3, camera ``vignetted``, 128²
px, 9x9 views) under diffuse, grazing and flash light, and under a development light that only
this benchmark uses: the tuned scene's grazing light lowered from 15° to 10° above the skin
(``grazing_low``), long shadows over the dome's far slope, where the default's error was largest.
The parameters of the shadow fill were chosen on these; the held-out set is never run here
(its numbers are in ``depth_lighting.md``).  Report: ``assets/docs/reports/depth_robust_choices.md``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from depth.bench.cases import SETS, scene_config
from depth.bench.robust import run_method
from depth.report import add_report_option, command_line, markdown_table, publish_report
from depth.synthetic.lightfield import synthesize_lightfield

__all__ = ["VARIANTS", "LIGHTS", "dev_scene", "choices", "shadow_stage_cost", "main"]

LIGHTS = ("diffuse", "grazing", "grazing_low", "flash")
#: Elevation (deg) of the development light ``grazing_low`` (the tuned scenes' grazing light is at 15°).
GRAZING_LOW_ELEVATION_DEG = 10.0
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "shadow fill off": {"shadow_fill": False},
    "shadow fill + graph-cut weight": {"shadow_graph_cut": True},
    "shadow dark level 0.15": {"shadow_dark_level": 0.15},
    "shadow dark level 0.35": {"shadow_dark_level": 0.35},
    "sample weights (SAD/gradient terms)": {"sample_weights": True},
    "sample weights in the ZNCC term too": {"sample_weights": True, "zncc_sample_weights": True},
    "graph cut off": {"graph_cut": False},
}


def dev_scene(seed: int, light: str, size: int = 128):
    """A tuned-set scene under ``light`` (one of :data:`LIGHTS`; ``grazing_low`` is this bench's own)."""
    if light == "grazing_low":
        config = replace(scene_config("tuned", seed, "vignetted", "grazing", size),
                         grazing_elevation_deg=GRAZING_LOW_ELEVATION_DEG)
    else:
        config = scene_config("tuned", seed, "vignetted", light, size)
    return synthesize_lightfield(config)


def choices(variants: Sequence[str] = tuple(VARIANTS), size: int = 128, quiet: bool = False) -> dict[str, Any]:
    """Rows (variant, light, seed, metrics) on the tuned seeds."""
    from tqdm import tqdm

    seeds = SETS["tuned"]
    rows = []
    bar = tqdm(total=len(seeds) * len(LIGHTS) * len(variants), desc="robust choices", disable=quiet, unit="run")
    for seed in seeds:
        for light in LIGHTS:
            lf = dev_scene(seed, light, size)
            for name in variants:
                bar.set_postfix_str(f"{seed} {light} {name}")
                _, metrics = run_method(lf, "paper", **VARIANTS[name])
                rows.append({"variant": name, "light": light, "seed": seed, **metrics})
                bar.update()
    bar.close()
    return {"size_px": size, "seeds": list(seeds), "rows": rows}


def shadow_stage_cost(size: int = 380, repeats: int = 5) -> dict[str, Any]:
    """Wall time (s, best of ``repeats``) of the shadow mask and the fill on a ``size``² view.

    The view and the map are the tuned ``grazing_low`` scene's (seed 1, 128² px: its centre view
    and ground truth) resized to ``size``² (cubic): the shadows keep their share of the view.
    """
    import time

    import cv2

    from depth.estimation.texture_confidence import fill_from_confident, shadow_confidence

    lf = dev_scene(1, "grazing_low")
    view = cv2.resize(lf.centre_view, (size, size), interpolation=cv2.INTER_CUBIC)
    truth = cv2.resize(lf.ground_truth, (size, size), interpolation=cv2.INTER_CUBIC)
    sigma = 0.02  # about the global σ the pipeline measures under this light
    best = {"mask_s": np.inf, "fill_s": np.inf}
    for _ in range(repeats):
        start = time.perf_counter()
        weight, _ = shadow_confidence(view, sigma)
        mid = time.perf_counter()
        fill_from_confident(truth, weight)
        end = time.perf_counter()
        best = {"mask_s": min(best["mask_s"], mid - start), "fill_s": min(best["fill_s"], end - mid)}
    return {"size_px": size, **best, "low_share": float(np.mean(weight < 0.5))}


def _markdown(result: dict[str, Any]) -> str:
    rows = result["rows"]
    lines = [f"Tuned set only (seeds {', '.join(map(str, result['seeds']))}), camera `vignetted`, "
             f"{result['size_px']}² px, 9x9 views; `grazing_low`: the tuned grazing light at "
             f"{GRAZING_LOW_ELEVATION_DEG:g}° (a development light).  Cells: mean MSE×100 over the seeds "
             "(mean of the per-seed ratios to the same variant's diffuse error); last column: mean time (s).", ""]
    table = []
    for name in dict.fromkeys(r["variant"] for r in rows):
        sel = [r for r in rows if r["variant"] == name]
        diffuse = {r["seed"]: r["mse_x100"] for r in sel if r["light"] == "diffuse"}
        cells: list[Any] = [name]
        for light in LIGHTS:
            lr = [r for r in sel if r["light"] == light]
            mse = float(np.mean([r["mse_x100"] for r in lr]))
            if light == "diffuse":
                cells.append(f"{mse:.4f}")
            else:
                ratio = float(np.mean([r["mse_x100"] / diffuse[r["seed"]] for r in lr]))
                cells.append(f"{mse:.4f} ({ratio:.2f})")
        cells.append(float(np.mean([r["time_s"] for r in sel])))
        table.append(cells)
    lines.append(markdown_table(["variant", *LIGHTS, "time (s)"], table))
    cost = result.get("stage_cost")
    if cost:
        lines.append(f"Cost of the new stages on a {cost['size_px']}² px centre view with shadows "
                     f"({100 * cost['low_share']:.1f} % of the pixels below weight 0.5; best of 5, this machine "
                     f"under the load in the header): shadow mask {1000 * cost['mask_s']:.0f} ms, "
                     f"plane fill {1000 * cost['fill_s']:.0f} ms.  Without dark pixels the fill does not run.\n")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m depth.bench.robust_choices``."""
    parser = argparse.ArgumentParser(prog="python -m depth.bench.robust_choices", description=__doc__.split("\n")[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--size", type=int, default=128, help="view size (px)")
    parser.add_argument("--quiet", action="store_true")
    add_report_option(parser, "depth_robust_choices.md")
    args = parser.parse_args(argv)
    result = choices(args.variants, args.size, args.quiet)
    result["stage_cost"] = shadow_stage_cost()
    publish_report(args.report, "Robust-cost choices, tuned set (issue 10, round 3)", _markdown(result), result,
                   command=command_line("python -m depth.bench.robust_choices", argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
