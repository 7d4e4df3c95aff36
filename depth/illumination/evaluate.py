"""The paper's Table 1, honestly: every illumination method on pairs of a renderer the network never saw.

:func:`evaluate_methods` renders the test pairs (seeds of
``depth.synthetic.skin_images.SPLIT_SEEDS["test"]``) with the **held-out renderer variant**
(``variant="heldout"``: a fill light, a defocus disk, correlated noise, another tone curve; see
:mod:`depth.synthetic.skin_images`) by default, runs every method of :data:`TABLE_METHODS` on the
inputs, and scores each output against the reference, overall and per lighting condition:

* raw SSIM / PSNR / MSE, as the paper reports them;
* exposure-invariant scores (issue 11: Table 1's margins were mostly exposure): PSNR after the
  least-squares gain and offset per channel (``fitted_psnr``) and the SSIM of the detail layers
  (``detail_ssim``), :mod:`depth.illumination.image_metrics`;
* the band shift transfer of a half-pixel shift (:mod:`depth.illumination.shift_transfer`) and the
  parallax transfer between views of a textured plane (:mod:`depth.illumination.view_consistency`).

The classic baselines get their parameters tuned on the validation seeds of the *training*
renderer (:func:`tune_baselines`, by fitted PSNR; never on test seeds), as does the fusion
weight.  The paper's "% gain" figures (PSNR increase, MSE decrease of the fusion over each
classic baseline) are computed on raw and on fitted scores beside the paper's.
:func:`write_table_report` writes the report through :func:`depth.report.write_report`, with a
figure like the paper's Fig. 9.
"""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from depth.illumination.image_metrics import batch_metrics
from depth.synthetic.skin_images import CONDITIONS, make_pairs, split_seeds, stack_pairs

__all__ = ["TABLE_METHODS", "PAPER", "BASELINE_GRIDS", "method_functions", "tune_baselines", "evaluate_methods",
           "format_markdown", "write_table_report"]

#: Row label -> normalise method name (None: the input itself), in the order of the table.
TABLE_METHODS: dict[str, str | None] = {
    "input": None,
    "Tan-Triggs": "tan-triggs",
    "CIDRE": "cidre",
    "Shen": "shen",
    "Zuiderveld (CLAHE)": "clahe",
    "reflectance (Eq. 3)": "reflectance",
    "CGAN": "cgan",
    "CGAN + reflectance (fusion)": "fusion",
}

#: The paper's reported averages (Sec. 4.1 and Table 1) for the comparison.
PAPER = {"ssim": 0.83, "psnr": 22.29,
         "psnr_gain_pct": {"Tan-Triggs": 31.71, "CIDRE": 29.59, "Shen": 46.87, "Zuiderveld (CLAHE)": 45.85},
         "mse_drop_pct": {"Tan-Triggs": 69.61, "CIDRE": 62.19, "Shen": 68.13, "Zuiderveld (CLAHE)": 73.41}}

_BASELINES = ("Tan-Triggs", "CIDRE", "Shen", "Zuiderveld (CLAHE)")

#: Parameter grids of the classic baselines searched on validation (keyword -> values).
BASELINE_GRIDS: dict[str, dict[str, tuple]] = {
    "Tan-Triggs": {"gamma": (0.05, 0.1, 0.2, 0.4), "sigma0": (0.5, 1.0), "sigma1": (2.0, 4.0)},
    "CIDRE": {"window_px": (31, 61, 91), "smooth_sigma_px": (20.0, 40.0, 80.0)},
    "Shen": {"sigma_px": (12.0, 24.0, 48.0), "gamma": (0.4, 0.6, 0.8, 1.0)},
    "Zuiderveld (CLAHE)": {"clip_limit": (0.5, 1.0, 2.0, 4.0), "tiles": (2, 4, 8)},
}
_FUSION_GRID = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
_DETAIL_GRID = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)  # the CGAN's share in the detail band of the fusion


def _baseline_functions() -> dict[str, Callable[..., np.ndarray]]:
    from depth.illumination.baselines import cidre_views, clahe_views, shen_views, tan_triggs_views

    return {"Tan-Triggs": tan_triggs_views, "CIDRE": lambda v, **o: cidre_views(v, shared=False, **o),
            "Shen": shen_views, "Zuiderveld (CLAHE)": clahe_views}


def method_functions(weights: str | os.PathLike | None = None, fusion_weight: float | None = None,
                     baseline_params: dict[str, dict[str, Any]] | None = None,
                     fusion_detail_weight: float | None = None) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """Row label -> function (N, H, W, 3) -> (N, H, W, 3) for :data:`TABLE_METHODS`.

    Test images are independent, so CIDRE runs per image (``shared=False``); the CGAN and the
    reflectance of the fusion are computed once and shared with their own rows.
    ``baseline_params``: keyword options per baseline (from :func:`tune_baselines`);
    ``fusion_weight`` / ``fusion_detail_weight``: the fusion's CGAN shares in the smooth and the
    detail band (defaults: the module constants of :mod:`depth.illumination.fusion`; a given
    ``fusion_weight`` without a detail weight means the same share in both bands).
    """
    from depth.illumination.cgan import cgan_views
    from depth.illumination.decomposition import reflectance_views
    from depth.illumination.fusion import DEFAULT_DETAIL_WEIGHT, DEFAULT_FUSION_WEIGHT, fuse

    w = DEFAULT_FUSION_WEIGHT if fusion_weight is None else fusion_weight
    wd = DEFAULT_DETAIL_WEIGHT if fusion_weight is None and fusion_detail_weight is None else fusion_detail_weight
    params = baseline_params or {}
    cache: dict[tuple[str, int], np.ndarray] = {}

    def cached(name: str, fn: Callable[[np.ndarray], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
        def run(views: np.ndarray) -> np.ndarray:
            key = (name, id(views))
            if key not in cache:
                cache.clear() if len(cache) > 8 else None
                cache[key] = fn(views)
            return cache[key]
        return run

    cgan = cached("cgan", lambda v: cgan_views(v, weights=weights))
    refl = cached("refl", reflectance_views)
    base = _baseline_functions()
    funcs: dict[str, Callable[[np.ndarray], np.ndarray]] = {"input": lambda v: v}
    for label in _BASELINES:
        funcs[label] = (lambda fn, opts: (lambda v: fn(v, **opts)))(base[label], dict(params.get(label, {})))
    funcs["reflectance (Eq. 3)"] = refl
    funcs["CGAN"] = cgan
    funcs["CGAN + reflectance (fusion)"] = lambda v: fuse(cgan(v), refl(v), w, wd)
    return funcs


def tune_baselines(n_val: int = 16, shape: tuple[int, int] = (96, 96), weights: str | os.PathLike | None = None,
                   progress: bool = False) -> dict[str, Any]:
    """Grid-search each baseline's parameters and the fusion weight on validation pairs (fitted PSNR).

    Validation seeds of the training renderer; the test seeds and the held-out renderer play no
    part.  Returns ``{"params": {label: options}, "fusion_weight": w, "scores": ...}``.
    """
    from depth.illumination.cgan import cgan_views
    from depth.illumination.decomposition import reflectance_views
    from depth.illumination.fusion import fuse

    inputs, refs = stack_pairs(make_pairs(split_seeds("val", n_val), shape))

    def score(out: np.ndarray) -> float:
        return float(np.mean(batch_metrics(out, refs)["fitted_psnr"]))

    base = _baseline_functions()
    params, scores = {}, {}
    items = list(BASELINE_GRIDS.items())
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc="tuning baselines on validation", unit="method")
    for label, grid in items:
        keys = list(grid)
        results = []
        for values in itertools.product(*(grid[k] for k in keys)):
            opts = dict(zip(keys, values))
            results.append((score(base[label](inputs, **opts)), opts))
        best = max(results, key=lambda r: r[0])
        params[label] = best[1]
        scores[label] = {"best_fitted_psnr": best[0], "grid": [{"fitted_psnr": s, **o} for s, o in results]}
    g, r = cgan_views(inputs, weights=weights), reflectance_views(inputs)
    by_weight = {(w, wd): score(fuse(g, r, w, wd)) for w in _FUSION_GRID for wd in _DETAIL_GRID}
    best_w, best_wd = max(by_weight, key=by_weight.get)
    return {"params": params, "fusion_weight": best_w, "fusion_detail_weight": best_wd, "scores": scores,
            "fusion_fitted_psnr_by_weight": {f"{w}/{wd}": v for (w, wd), v in by_weight.items()},
            "n_val": n_val, "shape": list(shape)}


def _summary(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, float]:
    return {k: float(np.mean(v[mask])) for k, v in values.items()} | {"n": int(mask.sum())}


def evaluate_methods(n_test: int = 32, shape: tuple[int, int] = (96, 96), weights: str | os.PathLike | None = None,
                     fusion_weight: float | None = None, baseline_params: dict[str, dict[str, Any]] | None = None,
                     consistency_rows: int = 4, transfer_images: int = 8, progress: bool = True,
                     variant: str = "heldout", fusion_detail_weight: float | None = None) -> dict[str, Any]:
    """Table 1 on ``n_test`` test pairs of renderer ``variant`` (default: the held-out one)."""
    from depth.illumination.shift_transfer import shift_transfer
    from depth.illumination.view_consistency import parallax_transfer, synthetic_view_row

    if n_test < 4:
        raise ValueError(f"n_test must be >= 4 (one pair per lighting condition), got {n_test}")
    t0 = time.perf_counter()
    pairs = make_pairs(split_seeds("test", n_test), shape, progress=progress, variant=variant)
    inputs, refs = stack_pairs(pairs)
    conditions = np.array([CONDITIONS.index(p.condition) for p in pairs])
    funcs = method_functions(weights, fusion_weight, baseline_params, fusion_detail_weight)
    rows = [synthetic_view_row(s, variant=variant) for s in split_seeds("test", consistency_rows, offset=n_test)]
    table: dict[str, Any] = {}
    outputs: dict[str, np.ndarray] = {}
    timing: dict[str, float] = {}
    transfer: dict[str, dict[str, float]] = {}
    parallax: dict[str, dict[str, float]] = {}
    items = list(funcs.items())
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc="Table 1 methods", unit="method")
    for label, fn in items:
        t = time.perf_counter()
        out = np.asarray(fn(inputs), dtype=np.float32)
        timing[label] = (time.perf_counter() - t) / len(inputs)
        outputs[label] = out
        m = batch_metrics(out, refs)
        row = {"all": _summary(m, np.ones(len(pairs), bool)) | {"psnr_std": float(np.std(m["psnr"])),
                                                                 "fitted_psnr_std": float(np.std(m["fitted_psnr"]))}}
        for ci, (bright, elev) in enumerate(CONDITIONS):
            row[f"{bright}/{elev}"] = _summary(m, conditions == ci)
        table[label] = row
        transfer[label] = shift_transfer(fn, inputs[:transfer_images])
        parallax[label] = parallax_transfer(fn, rows)
    # The fusion reuses the CGAN and reflectance outputs computed for their own rows.
    timing["CGAN + reflectance (fusion)"] += timing["CGAN"] + timing["reflectance (Eq. 3)"]
    ours = table["CGAN + reflectance (fusion)"]["all"]
    gains = {b: {"psnr_gain_pct": 100 * (ours["psnr"] / table[b]["all"]["psnr"] - 1),
                 "mse_drop_pct": 100 * (1 - ours["mse"] / table[b]["all"]["mse"]),
                 "fitted_psnr_gain_pct": 100 * (ours["fitted_psnr"] / table[b]["all"]["fitted_psnr"] - 1),
                 "fitted_psnr_gain_db": ours["fitted_psnr"] - table[b]["all"]["fitted_psnr"]} for b in _BASELINES}
    return {
        "variant": variant, "n": len(pairs), "shape": list(shape), "seeds": [pairs[0].seed, pairs[-1].seed],
        "table": table, "gains_of_fusion": gains, "shift_transfer": transfer, "parallax_transfer": parallax,
        "consistency_rows": consistency_rows, "seconds_per_image": timing, "paper": PAPER,
        "fusion_weight": fusion_weight, "fusion_detail_weight": fusion_detail_weight,
        "baseline_params": baseline_params or {},
        "elapsed_s": time.perf_counter() - t0,
        "_examples": {"inputs": inputs, "refs": refs, "outputs": outputs, "conditions": conditions},
    }


def format_markdown(result: dict[str, Any]) -> str:
    """The table (overall and per condition), the gains, shift and parallax transfer as Markdown."""
    from depth.report import markdown_table

    groups = [f"{b}/{e}" for b, e in CONDITIONS]
    lines = [f"Test pairs of the **{result['variant']}** renderer: {result['n']} of {result['shape'][0]}x"
             f"{result['shape'][1]} px (seeds {result['seeds'][0]}..{result['seeds'][1]}); MSE in 8-bit levels squared; "
             "fitted PSNR = PSNR after the least-squares gain and offset per channel; detail SSIM = SSIM of the "
             "RMS-normalised detail layers (image minus its Gaussian blur, sigma 3 px).", ""]
    lines.append(markdown_table(
        ["method", "SSIM", "PSNR dB", "MSE", "fitted PSNR dB", "detail SSIM"]
        + [f"{g} fitted PSNR" for g in groups],
        [[label, r["all"]["ssim"], r["all"]["psnr"], r["all"]["mse"], r["all"]["fitted_psnr"], r["all"]["detail_ssim"]]
         + [r[g]["fitted_psnr"] for g in groups] for label, r in result["table"].items()], digits=3))
    inp = result["table"]["input"]["all"]["fitted_psnr"]
    ours = result["table"]["CGAN + reflectance (fusion)"]["all"]
    lines += [f"Fusion, all test pairs: SSIM {ours['ssim']:.3f}, PSNR {ours['psnr']:.2f} dB, fitted PSNR "
              f"{ours['fitted_psnr']:.2f} dB (input {inp:.2f} dB: {ours['fitted_psnr'] - inp:+.2f} dB; target +3 dB); "
              f"paper: SSIM {PAPER['ssim']}, PSNR {PAPER['psnr']} dB.", ""]
    lines.append(markdown_table(
        ["over baseline", "PSNR gain % (ours, raw)", "PSNR gain % (paper)", "MSE drop % (ours, raw)",
         "MSE drop % (paper)", "fitted PSNR gain % (ours)", "fitted PSNR gain dB (ours)"],
        [[b, g["psnr_gain_pct"], PAPER["psnr_gain_pct"][b], g["mse_drop_pct"], PAPER["mse_drop_pct"][b],
          g["fitted_psnr_gain_pct"], g["fitted_psnr_gain_db"]] for b, g in result["gains_of_fusion"].items()], digits=1))
    bands = list(next(iter(result["shift_transfer"].values())))
    pbands = list(next(iter(result["parallax_transfer"].values())))
    lines += ["Shift transfer: share of a half-pixel Fourier shift of the input that survives, per band (cycles/px); "
              f"parallax transfer: share of the disparity (0.45 px) between neighbouring views of a textured plane "
              f"that survives ({result['consistency_rows']} rows of 5 views, own sensor noise per view); target >= 0.9 "
              "at 0.2-0.45 cycles/px.", ""]
    lines.append(markdown_table(
        ["method"] + [f"shift {b}" for b in bands] + [f"parallax {b}" for b in pbands] + ["s / image"],
        [[label] + [result["shift_transfer"][label][b] for b in bands]
         + [result["parallax_transfer"][label][b] for b in pbands] + [result["seconds_per_image"][label]]
         for label in result["table"]], digits=2))
    return "\n".join(lines) + "\n"


def _figure(result: dict[str, Any], path: Path, per_condition: int = 2, dpi: int = 60) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ex = result["_examples"]
    idx = [int(i) for ci in range(len(CONDITIONS)) for i in np.flatnonzero(ex["conditions"] == ci)[:per_condition]]
    cols = ["input", "reference"] + [k for k in result["table"] if k != "input"]
    fig, axes = plt.subplots(len(idx), len(cols), figsize=(1.6 * len(cols), 1.6 * len(idx)), squeeze=False)
    for r, i in enumerate(idx):
        for c, name in enumerate(cols):
            img = ex["refs"][i] if name == "reference" else ex["outputs"][name][i]
            ax = axes[r, c]
            ax.imshow(np.clip(img, 0, 1))
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(name.replace(" (", "\n("), fontsize=7)
            if c == 0:
                b, e = CONDITIONS[ex["conditions"][i]]
                ax.set_ylabel(f"{b}, {e}", fontsize=7)
    fig.tight_layout()
    from depth.fileio import save_figure_png

    save_figure_png(fig, path, dpi=dpi)


def write_table_report(results: list[dict[str, Any]], tuning: dict[str, Any] | None, path_md: str | os.PathLike,
                       command: str | None = None) -> dict[str, Path]:
    """Write the Table 1 report (Markdown + JSON via :func:`depth.report.write_report`) and its figure.

    ``results``: one :func:`evaluate_methods` result per renderer variant; the figure shows the
    first.  Returns the paths of the report, its JSON and the figure.
    """
    from depth.report import write_report

    path_md = Path(path_md)
    body = []
    if tuning:
        body += ["Baseline parameters and the fusion weight, chosen on validation seeds of the training renderer "
                 f"({tuning['n_val']} pairs, fitted PSNR): {tuning['params']}, fusion weight {tuning['fusion_weight']} "
                 f"(smooth band), {tuning.get('fusion_detail_weight')} (detail band, sigma 2 px).", ""]
    for res in results:
        body += [f"## {res['variant']} renderer", "", format_markdown(res)]
    figure = path_md.with_name(path_md.stem + "_fig9.png")
    body += [f"Examples ({results[0]['variant']} renderer, two per lighting condition): "
             f"![Fig. 9-like examples]({figure.name})"]
    data = {"tuning": tuning, "results": [{k: v for k, v in r.items() if not k.startswith("_")} for r in results]}
    md, js = write_report(path_md, "Table 1: illumination methods on held-out pairs", "\n".join(body), data, command)
    _figure(results[0], figure)
    return {"markdown": md, "json": js, "figure": figure}
