"""Where the illumination methods' error is: ``python -m depth.bench.illumination_errors``.

For the input, the CGAN and the fusion, on validation pairs of the training renderer (what the
methods were tuned on) and on test pairs of the held-out renderer (what they were not): the
exposure-fitted PSNR per kind of key light, and per frequency band the gain a perfect job in
that band alone would bring (:func:`depth.illumination.error_bands.band_oracle_gains`).
Writes a report (Markdown + JSON, :func:`depth.report.write_report`)::

    python -m depth.bench.illumination_errors [--n 32] [--size 96] [--weights FILE] [--report FILE.md]
"""

from __future__ import annotations

import argparse
from typing import Any, Sequence

import numpy as np

__all__ = ["SPLITS", "run_benchmark", "to_markdown", "main"]

#: Report part -> (seed split, renderer variant).
SPLITS: dict[str, tuple[str, str]] = {"validation (training renderer)": ("val", "train"),
                                      "test (held-out renderer)": ("test", "heldout")}


def run_benchmark(n: int = 32, size: int = 96, weights: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Fitted PSNR per light kind and band oracle gains of input, CGAN and fusion; JSON-ready."""
    from depth.illumination.cgan import cgan_views
    from depth.illumination.decomposition import reflectance_views
    from depth.illumination.error_bands import band_oracle_gains, mean_fitted_psnr
    from depth.illumination.fusion import DEFAULT_FUSION_WEIGHT, fuse
    from depth.synthetic.skin_images import LIGHT_KINDS, make_pairs, split_seeds, stack_pairs

    parts = {}
    for part, (split, variant) in SPLITS.items():
        pairs = make_pairs(split_seeds(split, n), (size, size), progress=progress, variant=variant)
        inputs, refs = stack_pairs(pairs)
        g = cgan_views(inputs, weights=weights)
        outputs = {"input": inputs, "CGAN": g,
                   "fusion": fuse(g, reflectance_views(inputs), DEFAULT_FUSION_WEIGHT)}
        kinds = np.array([p.lighting.kind for p in pairs])
        parts[part] = {
            "seeds": [pairs[0].seed, pairs[-1].seed], "variant": variant,
            "count_by_light": {k: int((kinds == k).sum()) for k in LIGHT_KINDS},
            "fitted_psnr": {m: {"all": mean_fitted_psnr(o, refs),
                                **{k: mean_fitted_psnr(o[kinds == k], refs[kinds == k]) for k in LIGHT_KINDS
                                   if (kinds == k).any()}} for m, o in outputs.items()},
            "band_oracle_gain_db": {m: band_oracle_gains(o, refs) for m, o in outputs.items()},
        }
    return {"n": n, "size_px": size, "weights": weights, "parts": parts}


def to_markdown(report: dict[str, Any]) -> str:
    from depth.report import markdown_table

    lines = [f"{report['n']} pairs of {report['size_px']} px per part; fitted PSNR = PSNR after the least-squares "
             "gain and offset per channel (dB).  Band oracle: the fitted-PSNR gain (dB) when the method's band "
             "(difference of Gaussians, sigmas in px) is replaced by the reference's - the band with the largest "
             "gain is where the error is.", ""]
    for part, r in report["parts"].items():
        kinds = [k for k, c in r["count_by_light"].items() if c]
        lines += [f"## {part}", "", f"Seeds {r['seeds'][0]}..{r['seeds'][1]}, renderer variant {r['variant']}, "
                  f"pairs per key light {r['count_by_light']}.", ""]
        lines.append(markdown_table(["method", "fitted PSNR all"] + [f"fitted PSNR {k}" for k in kinds],
                                    [[m, v["all"]] + [v[k] for k in kinds] for m, v in r["fitted_psnr"].items()],
                                    digits=2))
        bands = list(next(iter(r["band_oracle_gain_db"].values())))
        lines += ["", markdown_table(["method"] + [f"oracle gain {b}" for b in bands],
                                     [[m] + [v[b] for b in bands] for m, v in r["band_oracle_gain_db"].items()],
                                     digits=2), ""]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    from depth.report import add_report_option, command_line, publish_report

    parser = argparse.ArgumentParser(prog="python -m depth.bench.illumination_errors", description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=32, help="pairs per part")
    parser.add_argument("--size", type=int, default=96, help="image size (px)")
    parser.add_argument("--weights", default=None, help="generator file (default: the bundled one)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    add_report_option(parser, "illumination_errors.md", "--out")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    if args.n < 1 or args.size < 16:
        parser.error("--n must be >= 1 and --size >= 16")
    import torch

    torch.set_num_threads(args.threads)
    report = run_benchmark(args.n, args.size, args.weights, progress=not args.quiet)
    publish_report(args.report, "Where the illumination methods' error is", to_markdown(report), report,
                   command=command_line("python -m depth.bench.illumination_errors", argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
