"""What the CGAN's uses cost in the depth pipeline at Lytro size: ``python -m depth.bench.normalise_timing``.

On one generated skin light field (:mod:`depth.synthetic.lightfield`, 9x9 views of 380² px by
default, seed 11, diffuse light: the light field of ``depth.bench.performance``) it runs, in one
process, the pipeline with each variant of :data:`depth.bench.normalise.VARIANTS` named by
``--variants`` (default: matching alone, ``guide=cgan``, ``normalise=cgan_shared`` and the chain
with it; ``normalise-cgan`` runs the generator on all 81 views) and reports its wall and CPU time,
the time of the ``normalise`` and ``guide`` stages and the number of generator passes (the chain
``normalise="cgan_shared"``, ``guide="cgan"`` runs it once, on the centre view: the normalise stage
hands its pass to the guide).  Writes a report (Markdown + JSON beside it)::

    python -m depth.bench.normalise_timing [--size 380] [--views 9] [--seed 11] [--threads 1]
        [--variants ...] [--report FILE.md]
"""

from __future__ import annotations

import argparse
import time
from typing import Any, Sequence

__all__ = ["DEFAULT_VARIANTS", "run_timing", "to_markdown", "main"]

#: Variants of :data:`depth.bench.normalise.VARIANTS` timed by default.
DEFAULT_VARIANTS = ("matching", "guide-cgan", "normalise-shared", "chain-shared")


def run_timing(size: int = 380, views: int = 9, seed: int = 11,
               variants: Sequence[str] = DEFAULT_VARIANTS) -> dict[str, Any]:
    """Each variant once on the (size, views, seed) light field; returns a JSON-ready dict."""
    from depth.bench.normalise import VARIANTS
    from depth.estimation.metrics import disparity_metrics
    from depth.illumination import cgan
    from depth.pipeline import DepthConfig, estimate
    from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield

    lf = synthesize_lightfield(SynthConfig(shape=(size, size), n_views=views, seed=seed))
    passes = {"n": 0}
    features = cgan.UNetGenerator._features

    def counted(self, x):  # one call per batch the generator sees; counts views
        passes["n"] += int(x.shape[0])
        return features(self, x)

    runs = {}
    cgan.UNetGenerator._features = counted
    try:
        for vid in variants:
            name, overrides = VARIANTS[vid]
            passes["n"] = 0
            start, cpu = time.perf_counter(), time.process_time()
            disparity, _, diag = estimate(lf, DepthConfig(**overrides), track_memory=False)
            runs[name] = {"wall_s": time.perf_counter() - start, "cpu_s": time.process_time() - cpu,
                          **{f"{stage}_{kind}": diag["stages"].get(stage, {}).get(f"time_{kind}" if kind == "s" else kind, 0.0)
                             for stage in ("normalise", "guide") for kind in ("s", "cpu_s")},
                          "generator_views": passes["n"], **disparity_metrics(disparity, lf.ground_truth)}
    finally:
        cgan.UNetGenerator._features = features
    return {"size_px": size, "n_views": views, "seed": seed, "runs": runs}


def to_markdown(result: dict[str, Any]) -> str:
    """One row per variant: wall / CPU, the normalise and guide stages, generator passes, accuracy."""
    from depth.report import markdown_table

    ref = next(iter(result["runs"].values()))["wall_s"]
    text = (f"Generated skin light field (depth.synthetic.lightfield): {result['n_views']}x{result['n_views']} views "
            f"of {result['size_px']}² px, seed {result['seed']}, diffuse light; one run per variant, one process; "
            "generator views: how many views the CGAN generator processed in the run. x first: wall time over the "
            "first row's. CPU: process CPU time of all threads, which a crowded machine changes less than the "
            "wall time.\n\n")
    text += markdown_table(["variant", "wall (s)", "CPU (s)", "x first", "normalise (s)", "normalise CPU (s)",
                            "guide (s)", "guide CPU (s)", "generator views", "MSE×100", "BadPix(0.07)"],
                           [[name, r["wall_s"], r["cpu_s"], r["wall_s"] / ref, r["normalise_s"], r["normalise_cpu_s"],
                             r["guide_s"], r["guide_cpu_s"], r["generator_views"], r["mse_x100"], r["badpix_007"]]
                            for name, r in result["runs"].items()], digits=3)
    return text


def main(argv: Sequence[str] | None = None) -> int:
    from depth.bench.normalise import VARIANTS
    from depth.bench.performance import add_lytro_scene_options
    from depth.report import add_report_option, command_line, publish_report

    parser = argparse.ArgumentParser(prog="python -m depth.bench.normalise_timing", description=__doc__.splitlines()[0])
    add_lytro_scene_options(parser)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS), choices=list(VARIANTS))
    add_report_option(parser, "bench_normalise_timing.md", "--out")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    result = run_timing(args.size, args.views, args.seed, args.variants)
    publish_report(args.report, "What the CGAN's uses cost in the depth pipeline", to_markdown(result), result,
                   command=command_line("python -m depth.bench.normalise_timing", argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
