"""Calibrate ``z_std_m`` on generated light fields; report its coverage, tuned and held-out.

``python -m depth.bench.uncertainty [--write]``

1. The paper pipeline runs on the *tuned* scenes of :mod:`depth.bench.cases` (several camera
   cases and lights, so the evidence spans easy and hard skin) with ``keep_evidence``.
2. Least squares of ``log |error| + 0.635`` on the design matrix of
   :func:`depth.estimation.uncertainty.feature_matrix` (``E log|Z| = -0.635`` for a Gaussian
   ``Z``, so the fit estimates ``log σ``), minus ``log κ``; then one additive constant so that
   68.3 % of the tuned cells fall within 1σ.
3. The same model on the *held-out* scenes, never fitted on: the share within 1σ and 2σ there,
   per scene and overall, and the share within 1σ in each quintile of σ (a calibrated σ keeps
   68 % in every quintile, not only overall).

``--write`` stores the coefficients in ``assets/calibration/depth_uncertainty.json``, which the
pipeline reads.  The report goes to ``assets/docs/reports/depth_uncertainty.md``.
"""

from __future__ import annotations

import argparse
import sys
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from depth.bench.cases import SETS, make_scene
from depth.estimation.uncertainty import CALIBRATION_PARTS, disparity_std, feature_matrix
from depth.fileio import atomic_save_bytes
from depth.pipeline import estimate, preset
from depth.report import markdown_table, write_report

__all__ = ["collect", "fit", "coverage", "main"]

SCENES = (("equal", "diffuse", 9), ("vignetted", "diffuse", 9), ("devignetted", "diffuse", 9),
          ("vignetted", "flash", 9), ("vignetted", "grazing", 9), ("vignetted", "diffuse", 5))
BORDER = 15
#: E[log |Z|] for a standard normal Z.
E_LOG_ABS_NORMAL = -0.6351814227307392


def collect(which: str, size: int = 96, seeds: Sequence[int] | None = None, quiet: bool = False) -> list[dict]:
    """Per scene: evidence, disparity, label step and the truth (inner region kept at use)."""
    from tqdm import tqdm

    seeds = SETS[which][:2] if seeds is None else seeds  # the calibration's two seeds per set
    out = []
    jobs = [(seed, case, light, views) for seed in seeds for case, light, views in SCENES]
    for seed, case, light, views in tqdm(jobs, desc=f"uncertainty {which}", disable=quiet):
        lf = make_scene(which, seed, case, light, size, views)
        disparity, _, diag = estimate(lf, preset("paper"), track_memory=False, keep_evidence=True)
        out.append({"name": f"{which} seed {seed} {case}/{light} {views}x{views}", "evidence": diag["evidence"],
                    "disparity": disparity, "kappa": diag["label_step_px"], "truth": lf.ground_truth})
    return out


def _inner(a: np.ndarray) -> np.ndarray:
    return a[BORDER:-BORDER, BORDER:-BORDER].ravel()


def _design(scene: dict) -> tuple[np.ndarray, np.ndarray]:
    x = feature_matrix(scene["evidence"], scene["disparity"], scene["kappa"])
    h, w = scene["disparity"].shape
    keep = np.zeros((h, w), bool)
    keep[BORDER:-BORDER, BORDER:-BORDER] = True
    err = np.abs(scene["disparity"] - scene["truth"]).ravel()[keep.ravel()]
    return x[keep.ravel()], err


def fit(scenes: list[dict]) -> np.ndarray:
    """Coefficients of the log-linear model, calibrated to 68.3 % coverage on ``scenes``."""
    xs, ys, logk = [], [], []
    for scene in scenes:
        x, err = _design(scene)
        xs.append(x)
        ys.append(np.log(err + 1e-4) - E_LOG_ABS_NORMAL)
        logk.append(np.full(err.size, math.log(scene["kappa"])))
    x, y, lk = np.concatenate(xs), np.concatenate(ys), np.concatenate(logk)
    coef, *_ = np.linalg.lstsq(x, y - lk, rcond=None)
    ratios = np.concatenate([_design(s)[1] / _sigma(s, coef) for s in scenes])
    coef[0] += math.log(float(np.quantile(ratios, 0.6827)))
    return coef


def _sigma(scene: dict, coef: np.ndarray) -> np.ndarray:
    sigma = disparity_std(scene["evidence"], scene["disparity"], scene["kappa"], coefficients=coef)
    return _inner(sigma)


def coverage(scenes: list[dict], coef: np.ndarray) -> dict[str, Any]:
    """Share of cells within 1σ / 2σ, per scene, overall and per quintile of σ."""
    per_scene, ratios, sigmas = [], [], []
    for scene in scenes:
        err = _inner(np.abs(scene["disparity"] - scene["truth"]))
        sigma = _sigma(scene, coef)
        r = err / sigma
        per_scene.append({"scene": scene["name"], "within_1sigma": float(np.mean(r <= 1)),
                          "within_2sigma": float(np.mean(r <= 2)), "median_sigma_px": float(np.median(sigma)),
                          "rms_error_px": float(np.sqrt(np.mean(err**2)))})
        ratios.append(r)
        sigmas.append(sigma)
    r, s = np.concatenate(ratios), np.concatenate(sigmas)
    edges = np.quantile(s, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    quint = [float(np.mean(r[(s >= lo) & (s <= hi)] <= 1)) for lo, hi in zip(edges[:-1], edges[1:])]
    return {"within_1sigma": float(np.mean(r <= 1)), "within_2sigma": float(np.mean(r <= 2)),
            "within_1sigma_by_sigma_quintile": quint, "per_scene": per_scene}


def _markdown(result: dict[str, Any]) -> str:
    lines = ["Paper pipeline, scenes of 96² px: " + ", ".join(f"{c}/{l} ({v}x{v} views)" for c, l, v in SCENES)
             + f"; 15 px border excluded.  Model coefficients (1, log curvature, log(1 - peak ratio), log view "
             f"disagreement, log roughness, log texture bound): {[round(c, 4) for c in result['coefficients']]}.", ""]
    rows = []
    for which in ("tuned", "held_out"):
        c = result[which]
        rows.append([which.replace("_", "-"), c["within_1sigma"], c["within_2sigma"],
                     " / ".join(f"{q:.2f}" for q in c["within_1sigma_by_sigma_quintile"])])
    lines.append(markdown_table(["set", "within 1σ (target 0.683)", "within 2σ (Gaussian 0.954)",
                                 "within 1σ per quintile of σ (low → high)"], rows))
    lines += ["", "Per scene:", ""]
    rows = [[s["scene"], s["within_1sigma"], s["within_2sigma"], s["median_sigma_px"], s["rms_error_px"]]
            for which in ("tuned", "held_out") for s in result[which]["per_scene"]]
    lines.append(markdown_table(["scene", "within 1σ", "within 2σ", "median σ (px)", "RMS error (px)"], rows, 4))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m depth.bench.uncertainty", description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--write", action="store_true", help="store the coefficients for the pipeline")
    parser.add_argument("--out-dir", type=Path, default=Path("assets/docs/reports"))
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    tuned = collect("tuned", args.size, quiet=args.quiet)
    coef = fit(tuned)
    held = collect("held_out", args.size, quiet=args.quiet)
    result = {"coefficients": coef.tolist(), "size_px": args.size, "tuned": coverage(tuned, coef),
              "held_out": coverage(held, coef)}
    if args.write:
        from assets import ASSETS_DIR

        target = ASSETS_DIR.joinpath(*CALIBRATION_PARTS)
        payload = {"coefficients": coef.tolist(), "features": ["1", "log curvature", "log(1 - peak ratio)",
                                                                "log view disagreement", "log roughness",
                                                                "log texture bound"],
                   "written_by": "python -m depth.bench.uncertainty --write",
                   "tuned_within_1sigma": result["tuned"]["within_1sigma"],
                   "held_out_within_1sigma": result["held_out"]["within_1sigma"]}
        atomic_save_bytes(target, (json.dumps(payload, indent=1) + "\n").encode("utf-8"))
        print(f"wrote {target}")
    path, _ = write_report(args.out_dir / "depth_uncertainty.md", "z_std_m calibration (issue 10)",
                           _markdown(result), result,
                               command="python -m depth.bench.uncertainty " + " ".join(sys.argv[1:] if argv is None else argv))
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
