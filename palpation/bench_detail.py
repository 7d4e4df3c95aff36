"""Where the depth pipeline loses the skin's fine relief: slope agreement per band after each stage.

``python -m palpation.bench_detail`` generates the end-to-end chain's light fields
(:data:`depth.bench.sample_assets.SAMPLE_SYNTH_CONFIG`: 9x9 views of 128² px, diffuse light,
realistic camera; seed 2018 tuned, 2019 held out), written to 8 bits and read back as
``palpate depth`` reads them, and runs :func:`depth.pipeline.estimate` with ``keep_stages``:
the disparity after each stage of the optimisation (WTA and parabola on C_μ before the ZNCC
term, on the matched volume before and after the cost-slice filter, the graph cut's whole
labels, the sub-label refinement, the hole filling) is scored against the truth per band on
the skin with :func:`palpation.end_to_end.slope_band_agreement` (correlation and least-squares
gain of the x-slopes, the table ``palpation.end_to_end`` reports), beside the wrinkle depth
(:func:`depth.estimation.metrics.wrinkle_depth_recovery`, 4 px) and MSE×100.  Two sub-label
refinements are compared (the earlier default, a parabola on the matched volume, and the
default, ``DepthConfig.subpixel_zncc_weight`` / ``subpixel_search_labels``), then stages are left out
one at a time from the default.  This is the measurement behind ``assets/docs/depth.md``'s
section on detail.
"""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["stage_agreement", "REFINEMENTS", "ABLATIONS", "main"]

#: The sub-label refinements compared (label -> DepthConfig overrides).
REFINEMENTS: dict[str, dict[str, Any]] = {
    "parabola on the matched volume (before)": {"subpixel_zncc_weight": None, "subpixel_search_labels": 0},
    "C_μ + 0.3 ZNCC share, ±1 label, parabola (default)": {},
    "C_μ alone, ±1 label, parabola": {"subpixel_zncc_weight": 0.0},
}
#: One stage left out (or changed) at a time, from the default.
ABLATIONS: dict[str, dict[str, Any]] = {
    "default": {},
    "no ZNCC term": {"zncc_weight": 0.0},
    "ZNCC 3x3 windows": {"zncc_radius": 1},
    "no cost-slice filter": {"cost_filter": False},
    "filter radius 1": {"filter_radius": 1},
    "filter radius 3": {"filter_radius": 3},
    "no graph cut": {"graph_cut": False},
    "no hole filling": {"hole_filling": False},
    "hole filling by confidence": {"hole_fill_mode": "confidence"},
    "refinement without the ±1 search": {"subpixel_search_labels": 0},
    "refinement on C_μ alone": {"subpixel_zncc_weight": 0.0},
    "refinement with ZNCC share 0.5": {"subpixel_zncc_weight": 0.5},
}


def _lightfield(config, work: Path):
    from depth.lightfield.model import load_lightfield_npz, save_lightfield_npz
    from depth.synthetic.lightfield import synthesize_lightfield

    return load_lightfield_npz(save_lightfield_npz(synthesize_lightfield(config), work / "lightfield.npz",
                                                   dtype="uint8"))


def _scores(disparity: np.ndarray, truth: np.ndarray, spacing_m: float) -> dict[str, Any]:
    from depth.estimation.metrics import disparity_metrics, wrinkle_depth_recovery
    from palpation.end_to_end import slope_band_agreement

    d = np.asarray(disparity, np.float64)
    return {"bands": slope_band_agreement(d, truth, spacing_m),
            "wrinkle_depth_4px": wrinkle_depth_recovery(d, truth),
            "mse_x100": disparity_metrics(d, truth)["mse_x100"]}


def stage_agreement(lightfield, spacing_m: float, overrides: dict[str, Any] | None = None,
                    stages: bool = True) -> dict[str, dict[str, Any]]:
    """Per stage (or only the final map, ``stages`` False): slope bands, wrinkle depth, MSE×100 against the truth."""
    from depth.pipeline import DepthConfig, estimate

    disparity, _, diag = estimate(lightfield, DepthConfig(**(overrides or {})), track_memory=False,
                                  keep_stages=stages)
    truth = np.asarray(lightfield.ground_truth, np.float64)
    maps = dict(diag["stage_disparity"]) if stages else {}
    maps["final"] = disparity
    return {name: _scores(m, truth, spacing_m) for name, m in maps.items()}


def _cells(scores: dict[str, Any]) -> list[Any]:
    return ([f"{b['correlation']:.2f} / {b['gain']:.2f}" for b in scores["bands"]]
            + [scores["wrinkle_depth_4px"], scores["mse_x100"]])


def main(argv: list[str] | None = None) -> int:
    """Run the per-stage and the leave-one-out tables; write the report."""
    import argparse

    from tqdm import tqdm

    from depth.bench.sample_assets import SAMPLE_SYNTH_CONFIG
    from depth.report import add_report_option, command_line, markdown_table, publish_report
    from palpation.end_to_end import SLOPE_BANDS, parallax_configs

    parser = argparse.ArgumentParser(prog="python -m palpation.bench_detail", description=__doc__.split("\n")[0])
    add_report_option(parser, "depth_detail.md")
    parser.add_argument("--seeds", nargs="+", type=int, default=[2018, 2019],
                        help="light-field seeds (2018 tuned, 2019 held out)")
    parser.add_argument("--factors", nargs="+", type=float, default=[1.0],
                        help="multiples of the realistic camera's parallax (the parallax as filed is added)")
    parser.add_argument("--no-ablations", action="store_true", help="only the per-stage table")
    args = parser.parse_args(argv)
    cases = [(seed, label, cfg) for seed in args.seeds
             for label, cfg in parallax_configs(replace(SAMPLE_SYNTH_CONFIG, seed=seed), tuple(args.factors))]
    band_cols = [f"{lo:g}-{hi:g} c/mm corr / gain" for lo, hi in SLOPE_BANDS] + ["wrinkle depth (4 px)", "MSE×100"]
    stage_rows, ablation_rows, data = [], [], []
    jobs = [(c, "stages", name, o) for c in cases for name, o in REFINEMENTS.items()]
    if not args.no_ablations:
        jobs += [(c, "ablation", name, o) for c in cases for name, o in ABLATIONS.items()]
    with tempfile.TemporaryDirectory() as tmp:
        lightfields, finals = {}, {}  # finals: a configuration's final scores, run once (the stage runs hold some)
        for (seed, label, cfg), kind, name, overrides in tqdm(jobs, desc="detail"):
            key = (seed, label)
            if key not in lightfields:
                lightfields[key] = _lightfield(cfg, Path(tmp) / f"{seed}-{label.replace(' ', '_')}")
            run_key = (key, tuple(sorted(overrides.items())))
            if kind == "ablation" and run_key in finals:
                result = {"final": finals[run_key]}
            else:
                result = stage_agreement(lightfields[key], cfg.spacing_m, overrides, stages=kind == "stages")
                finals[run_key] = result["final"]
            data.append({"seed": seed, "parallax": label, "kind": kind, "config": name, "overrides": overrides,
                         "stages": result})
            if kind == "stages":
                stage_rows += [[seed, label, name, stage] + _cells(s) for stage, s in result.items()]
            else:
                ablation_rows.append([seed, label, name] + _cells(result["final"]))
    seeds = sorted({c[0] for c in cases})
    body = "\n".join([
        "Light fields of the end-to-end chain (`python -m palpation.end_to_end`): the bundled sample's camera, 9x9 "
        f"views of 128² px, diffuse light, seeds {', '.join(map(str, seeds))} (2018 tuned: every choice below was "
        "made on it; 2019 held out), 8-bit as `palpate depth` reads them. Each cell: correlation / least-squares gain "
        "of the estimate's x-slopes with the truth's in the band (`palpation.end_to_end.slope_band_agreement`, "
        "1/8 border); wrinkle depth: `depth.estimation.metrics.wrinkle_depth_recovery` (gain of the part above a "
        "4 px Gaussian, 15 px border); MSE×100 of the disparity (px²).", "",
        "## After each stage", "",
        "Stages (`depth.pipeline.estimate(..., keep_stages=True)`): `c_mu` WTA + parabola on C_μ before the ZNCC "
        "term; `matched` the same on the blend C_μ + ZNCC; `filter` after the cost-slice guided filter; `graph_cut` "
        "the cut's whole labels; `subpixel` after the sub-label refinement; `hole_fill` after hole filling; `final` "
        "the map `estimate` returns. The stages up to the cut are the same in both refinements.", "",
        markdown_table(["seed", "parallax", "refinement", "stage"] + band_cols, stage_rows),
        *([] if args.no_ablations else [
            "## One stage left out (or changed) at a time, from the default", "",
            markdown_table(["seed", "parallax", "variant"] + band_cols, ablation_rows)])])
    publish_report(args.report, "Depth detail: where the fine relief is lost, stage by stage", body,
                   {"cases": data}, command=command_line("python -m palpation.bench_detail", argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
