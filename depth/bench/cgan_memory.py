"""The CGAN generator's peak memory on views: ``python -m depth.bench.cgan_memory``.

What :func:`depth.illumination.cgan.generator_peak_bytes` (the depth pipeline's
:func:`depth.pipeline.estimated_peak_bytes` for a CGAN guide or normalisation) must predict: the
bytes one generator pass holds at its peak beyond what the process held before it - the U-Net's
activations at the views' size (torch's CPU tensors, which tracemalloc does not see).

Each case runs in a fresh subprocess (torch imported and the generator warmed up on a 32² view
first, so library start-up is not counted): the kernel's resident high-water mark (Linux
``VmHWM``, reset through ``/proc/self/clear_refs``) minus the resident size before the pass.
With ``MALLOC_MMAP_THRESHOLD_=65536`` (and ``MALLOC_TRIM_THRESHOLD_=0``) every tensor of 64 KiB or
more is its own mapping, given back when freed, so the peak is what the pass holds at once; the
``glibc defaults`` rows show what a process with glibc's adaptive thresholds holds (freed memory
kept for reuse, which later stages reuse: not additional).

Cases (:data:`CASES`): the bundled generator and three other architectures (random weights; the
activations do not depend on the weights), one view through ``normalise_views(..., "cgan")`` (the
guide: :data:`depth.illumination.cgan.SINGLE_VIEW_THREADS` thread), the shared correction's
centre pass (:func:`depth.illumination.shared_correction.centre_correction`), and a batch of 4
views (``normalise="cgan"``).  The formula's two constants were fitted on the ``tuned`` rows only;
the ``held-out`` rows (other sizes, a non-square view, another depth) were not used.  Writes a
report (Markdown + JSON beside it, :func:`depth.report.write_report`)::

    python -m depth.bench.cgan_memory [--report FILE.md]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

__all__ = ["ARCHITECTURES", "CASES", "GLIBC_CASE", "child_peak", "run_cases", "to_markdown", "main"]

#: name -> GeneratorConfig keywords (None: the bundled generator's file).
ARCHITECTURES: dict[str, dict[str, Any] | None] = {
    "bundled": None,
    "narrow (8..32, 4 levels)": {"base_width": 8, "max_width": 32, "depth": 4},
    "wide (32..64, 4 levels)": {"base_width": 32, "max_width": 64, "depth": 4},
    "shallow (16..64, 3 levels)": {"base_width": 16, "max_width": 64, "depth": 3},
}
#: (set, architecture, kind, height, width, views); kind "single" (one view, the guide), "shared"
#: (the shared correction's centre pass) or "batch" (run_generator on the views at once).
CASES: tuple[tuple[str, str, str, int, int, int], ...] = (
    ("tuned", "bundled", "single", 192, 192, 1),
    ("tuned", "bundled", "single", 380, 380, 1),
    ("tuned", "narrow (8..32, 4 levels)", "single", 380, 380, 1),
    ("tuned", "wide (32..64, 4 levels)", "single", 380, 380, 1),
    ("held-out", "bundled", "single", 96, 96, 1),
    ("held-out", "bundled", "single", 300, 420, 1),
    ("held-out", "bundled", "shared", 380, 380, 1),
    ("held-out", "bundled", "batch", 256, 256, 4),
    ("held-out", "shallow (16..64, 3 levels)", "single", 256, 256, 1),
    ("held-out", "wide (32..64, 4 levels)", "single", 192, 192, 1),
)
#: Environment of the exact rows: every tensor of 64 KiB or more its own mapping, unmapped when freed.
EXACT_MALLOC = {"MALLOC_MMAP_THRESHOLD_": "65536", "MALLOC_TRIM_THRESHOLD_": "0"}


def _resident_bytes(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"/proc/self/status has no {field}")


def _generator(architecture: str):
    from depth.illumination import cgan

    keywords = ARCHITECTURES[architecture]
    if keywords is None:
        return cgan.cached_generator()
    return cgan.UNetGenerator(cgan.GeneratorConfig(**keywords)).eval()


def child_peak(architecture: str, kind: str, height: int, width: int, n_views: int) -> dict[str, Any]:
    """In this (fresh) process: the bytes one pass holds at its peak beyond the resident size before it."""
    import gc

    import numpy as np

    from depth.illumination import cgan
    from depth.illumination.shared_correction import centre_correction

    model = _generator(architecture)
    rng = np.random.default_rng(0)

    def run(views: np.ndarray) -> None:
        if kind == "shared":
            centre_correction(views[0])
        elif kind == "single":
            with cgan.torch_threads(cgan.SINGLE_VIEW_THREADS):
                cgan.run_generator(model, views)
        else:
            cgan.run_generator(model, views, batch_size=n_views)

    if kind == "shared" and architecture != "bundled":
        raise ValueError("the shared correction runs the bundled generator only")
    run(rng.uniform(0.2, 0.8, (n_views, 32, 32, 3)).astype(np.float32))  # libraries' start-up, not counted
    views = rng.uniform(0.2, 0.8, (n_views, height, width, 3)).astype(np.float32)
    gc.collect()
    Path("/proc/self/clear_refs").write_text("5")
    before = _resident_bytes("VmRSS")
    run(views)
    peak = _resident_bytes("VmHWM") - before
    return {"peak_bytes": peak, "config": dict(vars(model.config))}


def _in_child(case: tuple[str, str, str, int, int, int], exact: bool) -> dict[str, Any]:
    _, architecture, kind, height, width, n_views = case
    env = {**os.environ, **(EXACT_MALLOC if exact else {})}
    if not exact:
        for name in EXACT_MALLOC:
            env.pop(name, None)
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-m", "depth.bench.cgan_memory", "--child",
                           json.dumps([architecture, kind, height, width, n_views])],
                          cwd=root, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"the child run of {case} failed (exit {done.returncode}): {tail}")
    return json.loads(done.stdout.strip().splitlines()[-1])


#: The case also run with glibc's defaults (what ``palpate depth`` runs with).
GLIBC_CASE = ("glibc defaults", "bundled", "single", 380, 380, 1)


def run_cases(cases: Sequence[tuple[str, str, str, int, int, int]] = CASES,
              glibc_cases: Sequence[tuple[str, str, str, int, int, int]] = (GLIBC_CASE,),
              progress: bool = True) -> dict[str, Any]:
    """Every case in a fresh process with exact malloc, ``glibc_cases`` with glibc's defaults."""
    from depth.illumination.cgan import GeneratorConfig, generator_peak_bytes

    runs = [(case, True) for case in cases] + [(case, False) for case in glibc_cases]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), desc="generator peak memory", unit="process")
    rows = []
    for case, exact in runs:
        got = _in_child(case, exact)
        set_name, architecture, kind, height, width, n_views = case
        estimate = generator_peak_bytes(GeneratorConfig(**got["config"]), height, width, n_views)
        rows.append({"set": set_name, "architecture": architecture, "kind": kind, "height_px": height,
                     "width_px": width, "n_views": n_views, "measured_bytes": got["peak_bytes"],
                     "estimate_bytes": estimate, "estimate_over_measured": estimate / got["peak_bytes"],
                     "measured_bytes_per_px": got["peak_bytes"] / (n_views * height * width)})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {"rows": rows}


def to_markdown(result: dict[str, Any]) -> str:
    """The report's Markdown: the cases' measured and estimated peaks and the formula."""
    from depth.illumination import cgan
    from depth.report import markdown_table

    text = (f"Peak bytes a generator pass holds (fresh process per row, VmHWM minus VmRSS before the pass), beside "
            f"`generator_peak_bytes`: per view and pixel {cgan.GENERATOR_FLOATS_PER_CHANNEL_PX:g} float32 per channel of "
            f"the first two levels' widths (w0 + w1) and {cgan.GENERATOR_FLOATS_PER_PX:g} more, plus "
            f"{cgan.GENERATOR_FIXED_BYTES / 2**20:g} MiB. The "
            "constants were fitted on the `tuned` rows only; `held-out` rows were not used. `glibc defaults`: the "
            "same pass without the exact malloc settings (memory glibc keeps for reuse after the pass counts).\n\n")
    text += markdown_table(["set", "architecture", "pass", "size (px)", "views", "measured (MiB)", "B/px (measured)",
                            "estimate (MiB)", "estimate / measured"],
                           [[r["set"], r["architecture"], r["kind"], f"{r['height_px']}x{r['width_px']}", r["n_views"],
                             r["measured_bytes"] / 2**20, r["measured_bytes_per_px"], r["estimate_bytes"] / 2**20,
                             r["estimate_over_measured"]] for r in result["rows"]], digits=3)
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m depth.bench.cgan_memory``: run the cases and write the report (Markdown + JSON)."""
    from depth.report import add_report_option, command_line, publish_report

    parser = argparse.ArgumentParser(prog="python -m depth.bench.cgan_memory", description=__doc__.splitlines()[0])
    parser.add_argument("--child", help=argparse.SUPPRESS)
    add_report_option(parser, "bench_cgan_memory.md")
    args = parser.parse_args(argv)
    if args.child:
        architecture, kind, height, width, n_views = json.loads(args.child)
        print(json.dumps(child_peak(architecture, kind, int(height), int(width), int(n_views))))
        return 0
    result = run_cases()
    publish_report(args.report, "The CGAN generator's peak memory", to_markdown(result), result,
                   command=command_line("python -m depth.bench.cgan_memory", argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
