"""What each robust-cost and refinement choice of issue 10 does to the error (one switch at a time).

``python -m depth.bench.ablation``: the paper pipeline with its defaults, and with one choice
switched, on three scenes of :mod:`depth.bench.cases` (camera ``vignetted``: diffuse light,
flash, grazing light) of the tuned and of the held-out set (first seed, 96² px, 9x9 views).
Variants: the ZNCC term of C_μ (:mod:`depth.estimation.zncc`) off, over all views, at other
shares, with a smaller window; the round-1 default (no ZNCC, the narrower range padding); the
flat-field as a local gain field (the ratio of the aligned low-passes) instead of the fitted
polynomial; Eq. 5's phase shift or cubic interpolation always, instead of the default's choice
(phase unless more than 0.1 % of the samples are saturated); saturated/black samples excluded
(alone and with the specular down-weighting); τ from the noise at 4 σ instead of 16 σ; the hole
filling as the paper reads ("raise") instead of symmetric.  (Measured in an earlier run and
left out here to keep the bench short: Jeon et al.'s τ = 0.5, per-view noise weights and the
confidence-driven hole filling, none better than the default.)

Report: ``assets/docs/reports/depth_ablation.md`` (+ JSON).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from depth.bench.cases import SETS, make_scene
from depth.bench.robust import run_method
from depth.report import markdown_table, write_report

__all__ = ["VARIANTS", "FLASH_DIAGNOSIS", "ablation", "flash_diagnosis", "main"]

VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "ZNCC term off": {"zncc_weight": 0.0},
    "round-1 default (no ZNCC, range pad 0.08 px)": {"zncc_weight": 0.0, "range_min_pad_px": 0.08},
    "ZNCC over all views": {"zncc_view_step": 1},
    "ZNCC share 0.5": {"zncc_weight": 0.5},
    "ZNCC only (share 1)": {"zncc_weight": 1.0},
    "ZNCC window 3x3": {"zncc_radius": 1},
    "range pad 0.08 px (round 1)": {"range_min_pad_px": 0.08},
    "local gain field (aligned low-pass ratio)": {"photometric": "lowpass"},
    "phase shift (Eq. 5) always": {"shift_method": "phase"},
    "cubic shift always": {"shift_method": "cubic"},
    "saturated/black samples excluded": {"sample_weights": True, "specular_weights": False},
    "+ specular down-weighting": {"sample_weights": True, "specular_weights": True},
    "τ at 4 σ": {"tau_noise_factor": 4.0},
    "hole fill: raise (paper as read)": {"hole_fill_mode": "raise"},
}
SCENES = (("vignetted", "diffuse"), ("vignetted", "flash"), ("vignetted", "grazing"))
#: What makes the flash hard: the same flash scene without its sheen, with the camera's exposure
#: lowered so that nothing saturates, and both (synthesiser options, not the benchmark's scenes).
FLASH_DIAGNOSIS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "flash as benchmarked": ({}, {}),
    "flash, no sheen": ({"flash_specular": 0.0}, {}),
    "flash, exposure 0.35 (no saturation)": ({}, {"exposure": 0.35}),
    "flash, no sheen, exposure 0.35": ({"flash_specular": 0.0}, {"exposure": 0.35}),
}
DIAGNOSIS_CONFIGS = {"default": {}, "round-1 default": VARIANTS["round-1 default (no ZNCC, range pad 0.08 px)"]}


def ablation(size: int = 96, quiet: bool = False) -> list[dict[str, Any]]:
    from tqdm import tqdm

    rows = []
    bar = tqdm(total=len(SETS) * len(SCENES) * len(VARIANTS), desc="ablation", disable=quiet)
    for which in SETS:
        seed = SETS[which][0]
        for case, light in SCENES:
            lf = make_scene(which, seed, case, light, size)
            for name, overrides in VARIANTS.items():
                _, metrics = run_method(lf, "paper", **overrides)
                rows.append({"set": which, "seed": seed, "scene": f"{case}/{light}", "variant": name, **metrics})
                bar.update()
    bar.close()
    return rows


def flash_diagnosis(size: int = 96, quiet: bool = False) -> list[dict[str, Any]]:
    """The flash scene of each set re-rendered without its sheen and/or its saturation (module doc)."""
    from dataclasses import replace

    from tqdm import tqdm

    from depth.bench.cases import scene_config
    from depth.estimation.photometric import SATURATION_LEVEL
    from depth.synthetic.lightfield import synthesize_lightfield

    rows = []
    bar = tqdm(total=len(SETS) * len(FLASH_DIAGNOSIS) * len(DIAGNOSIS_CONFIGS), desc="flash diagnosis", disable=quiet)
    for which in SETS:
        seed = SETS[which][0]
        for name, (synth, camera) in FLASH_DIAGNOSIS.items():
            config = scene_config(which, seed, "vignetted", "flash", size)
            config = replace(config, camera=replace(config.camera, **camera), **synth)
            lf = synthesize_lightfield(config)
            saturated = float((lf.views.max(axis=-1) >= SATURATION_LEVEL).mean())
            for label, overrides in DIAGNOSIS_CONFIGS.items():
                _, metrics = run_method(lf, "paper", **overrides)
                rows.append({"set": which, "seed": seed, "scene": name, "config": label,
                             "saturated_share": saturated, **metrics})
                bar.update()
    bar.close()
    return rows


def _diagnosis_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["## What makes the flash hard", "",
             "The flash scene (camera `vignetted`, first seed) re-rendered without its sheen and/or with the "
             "exposure lowered until nothing saturates; cells: MSE×100 / wrinkle correlation (4 px); "
             "`saturated` is the share of samples whose brightest channel is at full scale.", ""]
    for which in SETS:
        table = []
        for name in FLASH_DIAGNOSIS:
            sel = {r["config"]: r for r in rows if r["set"] == which and r["scene"] == name}
            table.append([name, next(iter(sel.values()))["saturated_share"],
                          *(f"{sel[c]['mse_x100']:.4f} / {sel[c]['wrinkle_corr_4px']:.2f}" for c in DIAGNOSIS_CONFIGS)])
        lines += [f"### {which.replace('_', '-')} set", "",
                  markdown_table(["scene", "saturated", *DIAGNOSIS_CONFIGS], table)]
    return "\n".join(lines)


def _markdown(rows: list[dict[str, Any]], size: int) -> str:
    lines = [f"Paper pipeline, one switch at a time; {size}² px, 9x9 views, first seed of each set; cells: "
             "MSE×100 / BadPix(0.07) / height RMS (µm) / wrinkle correlation (4 px).", ""]
    for which in SETS:
        table = []
        for name in VARIANTS:
            cells = [name]
            for case, light in SCENES:
                r = next(r for r in rows if r["set"] == which and r["variant"] == name
                         and r["scene"] == f"{case}/{light}")
                cells.append(f"{r['mse_x100']:.4f} / {r['badpix_007']:.3f} / {r['height_rms_um']:.1f} / "
                             f"{r['wrinkle_corr_4px']:.2f}")
            table.append(cells)
        lines += [f"## {which.replace('_', '-')} set", "",
                  markdown_table(["variant", *(f"{c}/{l}" for c, l in SCENES)], table)]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m depth.bench.ablation", description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--out-dir", type=Path, default=Path("assets/docs/reports"))
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    rows = ablation(args.size, args.quiet)
    diagnosis = flash_diagnosis(args.size, args.quiet)
    path, _ = write_report(args.out_dir / "depth_ablation.md", "Robust costs and hole filling, one switch at a time "
                           "(issue 10)", _markdown(rows, args.size) + "\n\n" + _diagnosis_markdown(diagnosis),
                           {"size_px": args.size, "rows": rows, "flash_diagnosis": diagnosis},
                           command="python -m depth.bench.ablation " + " ".join(sys.argv[1:] if argv is None else argv))
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
