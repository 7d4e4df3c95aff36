"""``palpate eval-illumination``: the paper's Table 1 on test pairs of the held-out renderer.

Tunes the classic baselines' parameters and the fusion weight on validation seeds of the
training renderer (``--no-tune``: the published defaults), then scores every method on the
test seeds of each ``--variant`` (default: ``heldout`` and ``train``), raw and exposure-invariant,
with the band shift transfer and the parallax transfer; writes the report (Markdown + JSON, via
``depth.report.write_report``) and a Fig. 9-like picture to ``--out`` and prints the tables.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="runs/illumination/table1.md", help="report path (.md; JSON and PNG beside)")
    parser.add_argument("--n-test", type=int, default=32, help="test pairs per renderer variant (8 per lighting condition)")
    parser.add_argument("--n-val", type=int, default=16, help="validation pairs for tuning the baselines")
    parser.add_argument("--size", type=int, default=96, help="test image size in px")
    parser.add_argument("--variant", nargs="+", default=["heldout", "train"], choices=["heldout", "train"],
                        help="renderer variants of the test pairs (the first one is pictured)")
    parser.add_argument("--weights", default=None, help="generator weights (default: bundled)")
    parser.add_argument("--fusion-weight", type=float, default=None, help="fix the fusion weight instead of tuning it")
    parser.add_argument("--no-tune", action="store_true", help="use the baselines' published parameters")
    parser.add_argument("--consistency-rows", type=int, default=4, help="view rows for the parallax transfer")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quiet", action="store_true")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    import torch

    from depth.illumination.evaluate import evaluate_methods, format_markdown, tune_baselines, write_table_report

    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    if args.n_val < 1:
        raise ValueError(f"--n-val must be >= 1, got {args.n_val}")
    out = Path(args.out)
    if out.suffix != ".md":
        raise ValueError(f"--out must name a .md report, got {args.out!r}")
    torch.set_num_threads(args.threads)
    shape = (args.size, args.size)
    tuning = None if args.no_tune else tune_baselines(args.n_val, shape, weights=args.weights, progress=not args.quiet)
    weight = args.fusion_weight if args.fusion_weight is not None else (tuning or {}).get("fusion_weight")
    detail_weight = None if args.fusion_weight is not None else (tuning or {}).get("fusion_detail_weight")
    results = [evaluate_methods(n_test=args.n_test, shape=shape, weights=args.weights, fusion_weight=weight,
                                fusion_detail_weight=detail_weight,
                                baseline_params=(tuning or {}).get("params"), consistency_rows=args.consistency_rows,
                                progress=not args.quiet, variant=v) for v in args.variant]
    for res in results:
        print(f"## {res['variant']} renderer\n")
        print(format_markdown(res))
    paths = write_table_report(results, tuning, out, command="palpate eval-illumination " + " ".join(sys.argv[2:]))
    print(" ".join(f"{k}: {v}" for k, v in paths.items()))
    return 0
