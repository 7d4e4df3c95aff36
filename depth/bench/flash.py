"""Where the flash's depth error sits (issue 10, round 5): ``python -m depth.bench.flash``.

The paired-lighting benchmark (:mod:`depth.bench.robust`) puts the default pipeline under a
flash near the lens at 2.65x / 1.80x its diffuse-light MSE (target 1.5x).  This benchmark splits
that error, per scene of :mod:`depth.bench.cases` (camera ``vignetted``, 128² px, 9x9 views):

* by the centre view's clipped pixels (a channel at ``SATURATION_LEVEL``) against the rest: the
  share of the squared error there, the MSE per pixel against the diffuse map's on the same
  pixels, and the wrinkle correlation (high-pass above a 4 px Gaussian) on each part;
* an oracle: the flash map with its clipped pixels (and a 2 px or 4 px dilation of them) replaced
  by the diffuse-light map of the same skin - the most any fix of those pixels alone could give;
* by scale: the error's part below and above a 4 px Gaussian;
* by configuration: the diffuse scene estimated with the configuration the flash's clipped
  samples switch on (cubic shift, detail refinement off), the flash with Eq. 5's phase shift
  forced, and the flash scene re-rendered without its sheen (``flash_specular = 0``);
* the centre view's share of spectral power above 0.35 cycles/px (the sheen's glints).

Writes ``assets/docs/reports/depth_flash/depth_flash_diagnosis.md`` (JSON beside it); ``--timing``
instead measures the CPU time of the default and of the pair option (``FLASH_PAIRS``) on a 380² px
light field under the flash and diffuse light (``depth_flash_timing.md``).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from depth.bench.cases import SETS, scene_config, scene_metrics
from depth.bench.robust import VARIANTS
from depth.estimation.channels import channel_max, channel_mean
from depth.estimation.photometric import SATURATION_LEVEL
from depth.report import markdown_table, write_report
from depth.synthetic.lightfield import synthesize_lightfield

__all__ = ["diagnose_scene", "flash_diagnosis", "main"]

BORDER = 15
#: What the flash's clipped samples switch on in the default pipeline (depth.pipeline rules).
FLASH_CONFIGURATION = {"shift_method": "cubic", "subpixel_zncc_weight": None, "subpixel_search_labels": 0}


def _estimate(lf, **overrides) -> np.ndarray:
    from depth.pipeline import DepthWarning, estimate, preset

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DepthWarning)
        return estimate(lf, preset("paper", **overrides), track_memory=False)[0]


def _mse(d: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    err = ((np.asarray(d, np.float64) - truth) ** 2)[BORDER:-BORDER, BORDER:-BORDER]
    if mask is not None and not mask.any():
        return float("nan")  # no such pixel in this scene (e.g. nothing clips): no figure, no warning
    return float(err.mean() if mask is None else err[mask].mean())


def _detail_corr(d: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float:
    """Correlation of the parts above a 4 px Gaussian of estimate and truth on ``mask`` (inner pixels)."""
    from scipy.ndimage import gaussian_filter

    inner = (slice(BORDER, -BORDER), slice(BORDER, -BORDER))
    a = (d - gaussian_filter(np.asarray(d, np.float64), 4.0))[inner][mask]
    b = (truth - gaussian_filter(np.asarray(truth, np.float64), 4.0))[inner][mask]
    return float(np.corrcoef(a, b)[0, 1]) if a.size > 2 else float("nan")


def _high_power_share(view: np.ndarray, cutoff: float = 0.35) -> float:
    grey = channel_mean(np.asarray(view, np.float32)).astype(np.float64)
    power = np.abs(np.fft.fft2(grey - grey.mean())) ** 2
    fy, fx = np.meshgrid(np.fft.fftfreq(grey.shape[0]), np.fft.fftfreq(grey.shape[1]), indexing="ij")
    return float(power[np.hypot(fy, fx) > cutoff].sum() / power.sum())


def diagnose_scene(which: str, seed: int, size: int = 128) -> dict[str, Any]:
    """Every number of the module docstring for one scene (set ``which``, ``seed``)."""
    from scipy.ndimage import binary_dilation, gaussian_filter

    flash_cfg = scene_config(which, seed, "vignetted", "flash", size)
    diffuse_lf = synthesize_lightfield(scene_config(which, seed, "vignetted", "diffuse", size))
    flash_lf = synthesize_lightfield(flash_cfg)
    truth = np.asarray(flash_lf.ground_truth, np.float64)
    d_diffuse, d_flash = _estimate(diffuse_lf), _estimate(flash_lf)
    base = _mse(d_diffuse, truth)
    uc, vc = flash_lf.centre_index
    centre = np.asarray(flash_lf.views[uc, vc], np.float32)
    clipped = channel_max(centre) >= SATURATION_LEVEL
    inner = (slice(BORDER, -BORDER), slice(BORDER, -BORDER))
    mask = clipped[inner]
    sq = ((d_flash - truth) ** 2)[inner]
    out: dict[str, Any] = {
        "set": which, "seed": seed, "diffuse_mse_x100": 100 * base, "flash_mse_x100": 100 * _mse(d_flash, truth),
        "ratio": _mse(d_flash, truth) / base, "clipped_share": float(mask.mean()),
        "clipped_error_share": float(sq[mask].sum() / sq.sum()),
        "clipped_ratio": _mse(d_flash, truth, mask) / _mse(d_diffuse, truth, mask),
        "rest_ratio": _mse(d_flash, truth, ~mask) / _mse(d_diffuse, truth, ~mask),
        "clipped_detail_corr": _detail_corr(d_flash, truth, mask), "rest_detail_corr": _detail_corr(d_flash, truth, ~mask),
        "clipped_detail_corr_diffuse": _detail_corr(d_diffuse, truth, mask),
        "rest_detail_corr_diffuse": _detail_corr(d_diffuse, truth, ~mask),
    }
    for r in (0, 2, 4):
        region = binary_dilation(clipped, iterations=r) if r else clipped
        out[f"oracle_dilate{r}_ratio"] = _mse(np.where(region, d_diffuse, d_flash), truth) / base
        out[f"oracle_dilate{r}_share"] = float(region[inner].mean())
    for name, d in (("flash", d_flash), ("diffuse", d_diffuse)):
        low = gaussian_filter(d - truth, 4.0)
        out[f"{name}_low_mse_x100"] = 100 * float(np.mean(low[inner] ** 2))
        out[f"{name}_high_mse_x100"] = 100 * float(np.mean(((d - truth) - low)[inner] ** 2))
    out["diffuse_with_flash_configuration_ratio"] = _mse(_estimate(diffuse_lf, **FLASH_CONFIGURATION), truth) / base
    out["flash_phase_shift_ratio"] = _mse(_estimate(flash_lf, shift_method="phase"), truth) / base
    no_sheen = synthesize_lightfield(replace(flash_cfg, flash_specular=0.0))
    out["flash_without_sheen_ratio"] = _mse(_estimate(no_sheen), truth) / base
    out["high_power_share_flash"] = _high_power_share(centre)
    out["high_power_share_diffuse"] = _high_power_share(diffuse_lf.views[uc, vc])
    out["flash_metrics"] = scene_metrics(d_flash, flash_lf.ground_truth, float(flash_lf.metadata["depth_per_disparity_m"]))
    return out


def flash_diagnosis(sets: Sequence[str] = tuple(SETS), seeds_per_set: int = 3, size: int = 128,
                    quiet: bool = False) -> dict[str, Any]:
    """:func:`diagnose_scene` for the first ``seeds_per_set`` seeds of each set."""
    from tqdm import tqdm

    jobs = [(which, seed) for which in sets for seed in SETS[which][:seeds_per_set]]
    rows = [diagnose_scene(which, seed, size) for which, seed in tqdm(jobs, desc="flash diagnosis", disable=quiet)]
    return {"size_px": size, "rows": rows}


#: The option measured by ``--timing``: the ``paper_flash_pairs`` variant of depth.bench.robust.
FLASH_PAIRS = VARIANTS["paper_flash_pairs"][1]


def pair_timing(size: int = 380, repeats: int = 2, seed: int = 11) -> dict[str, Any]:
    """CPU and wall time (s) of the default and of :data:`FLASH_PAIRS` on one ``size``² px, 9x9-view
    light field under the flash and under diffuse light (tuned camera, seed ``seed``), alternating."""
    import time

    from depth.bench.cases import make_scene
    from depth.pipeline import DepthWarning, estimate, preset

    rows = []
    for light in ("flash", "diffuse"):
        lf = make_scene("tuned", seed, "vignetted", light, size)
        for rep in range(repeats):
            for name, overrides in (("paper", {}), ("paper_flash_pairs", FLASH_PAIRS)):
                cpu, wall = time.process_time(), time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", DepthWarning)
                    _, _, diag = estimate(lf, preset("paper", **overrides), track_memory=False)
                rows.append({"light": light, "repeat": rep, "method": name, "cpu_s": time.process_time() - cpu,
                             "wall_s": time.perf_counter() - wall,
                             "pairs_cpu_s": diag["stages"].get("pairs", {}).get("cpu_s", 0.0),
                             "subpixel_cpu_s": diag["stages"]["subpixel"]["cpu_s"]})
    return {"size_px": size, "seed": seed, "rows": rows}


def _timing_markdown(result: dict[str, Any]) -> str:
    rows = result["rows"]
    table = []
    for light in dict.fromkeys(r["light"] for r in rows):
        best = {m: min((r for r in rows if r["light"] == light and r["method"] == m), key=lambda r: r["cpu_s"])
                for m in ("paper", "paper_flash_pairs")}
        for m, r in best.items():
            table.append([light, m, r["cpu_s"], r["wall_s"], r["pairs_cpu_s"], r["subpixel_cpu_s"],
                          r["cpu_s"] / best["paper"]["cpu_s"]])
    return "\n".join([f"One generated light field of {result['size_px']}² px, 9x9 views (tuned camera, seed "
                      f"{result['seed']}); each configuration run {max(r['repeat'] for r in rows) + 1} times, "
                      "alternating, the run of least CPU time shown.  `pairs` is the opposite-pair stage's CPU time.", "",
                      markdown_table(["light", "method", "CPU (s)", "wall (s)", "pairs CPU (s)", "subpixel CPU (s)",
                                      "CPU vs default"], table), ""])


def _markdown(result: dict[str, Any]) -> str:
    rows = result["rows"]
    lines = [f"Camera `vignetted`, {result['size_px']}² px, 9x9 views, the default `paper` pipeline, 15 px border.  "
             "*Clipped*: pixels where the flash's centre view reaches the saturation level in some channel.  "
             "Ratios are MSE over the diffuse-light map's MSE of the same skin (on the same pixels where a "
             "column says so).  Oracle: the flash map with the clipped pixels (dilated by r px) replaced by the "
             "diffuse map.  Detail corr: correlation of the parts above a 4 px Gaussian.", "",
             "## Where the error sits", ""]
    lines.append(markdown_table(
        ["set", "seed", "flash / diffuse", "clipped share", "error share on clipped", "ratio on clipped",
         "ratio on the rest", "detail corr clipped (diffuse)", "detail corr rest (diffuse)",
         "oracle r=0", "oracle r=2 (share)", "oracle r=4 (share)"],
        [[r["set"], r["seed"], r["ratio"], r["clipped_share"], r["clipped_error_share"], r["clipped_ratio"],
          r["rest_ratio"], f"{r['clipped_detail_corr']:.2f} ({r['clipped_detail_corr_diffuse']:.2f})",
          f"{r['rest_detail_corr']:.2f} ({r['rest_detail_corr_diffuse']:.2f})", r["oracle_dilate0_ratio"],
          f"{r['oracle_dilate2_ratio']:.2f} ({r['oracle_dilate2_share']:.2f})",
          f"{r['oracle_dilate4_ratio']:.2f} ({r['oracle_dilate4_share']:.2f})"] for r in rows]))
    lines += ["", "## By scale and by configuration", ""]
    lines.append(markdown_table(
        ["set", "seed", "flash MSE×100 below / above 4 px", "diffuse MSE×100 below / above 4 px",
         "diffuse scene, flash's configuration", "flash, phase shift", "flash without sheen",
         "power > 0.35 c/px flash / diffuse"],
        [[r["set"], r["seed"], f"{r['flash_low_mse_x100']:.4f} / {r['flash_high_mse_x100']:.4f}",
          f"{r['diffuse_low_mse_x100']:.4f} / {r['diffuse_high_mse_x100']:.4f}",
          r["diffuse_with_flash_configuration_ratio"], r["flash_phase_shift_ratio"], r["flash_without_sheen_ratio"],
          f"{r['high_power_share_flash']:.3f} / {r['high_power_share_diffuse']:.3f}"] for r in rows], digits=2))
    lines += ["", "The last three ratio columns are over the default's diffuse-light MSE of the same skin.", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m depth.bench.flash [--sets ...] [--seeds-per-set N] [--out-dir DIR]``."""
    parser = argparse.ArgumentParser(prog="python -m depth.bench.flash", description=__doc__.split("\n")[0])
    parser.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    parser.add_argument("--seeds-per-set", type=int, default=3, choices=(1, 2, 3))
    parser.add_argument("--size", type=int, default=128, help="view size (px) of the scenes")
    parser.add_argument("--out-dir", type=Path, default=Path("assets/docs/reports/depth_flash"))
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--timing", action="store_true",
                        help="instead: CPU time of the default and the pair option at --size (default 380 then)")
    args = parser.parse_args(argv)
    command = "python -m depth.bench.flash " + " ".join(sys.argv[1:] if argv is None else argv)
    if args.timing:
        result = pair_timing(args.size if args.size != 128 else 380)
        path, _ = write_report(args.out_dir / "depth_flash_timing.md", "Time of the flash's pair option (issue 10)",
                               _timing_markdown(result), result, command=command)
        print(path.read_text())
        return 0
    result = flash_diagnosis(args.sets, args.seeds_per_set, args.size, args.quiet)
    path, _ = write_report(args.out_dir / "depth_flash_diagnosis.md", "Where the flash's depth error sits (issue 10)",
                           _markdown(result), result, command=command)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
