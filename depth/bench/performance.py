"""Depth performance benchmark: the pipeline's time beside a plain WTA measured in the same run.

``python -m depth.bench.performance [--size 380] [--views 9] [--seed 11] [--repeat 1]
[--compute cpu cuda] [--opencv-reference] [--report assets/docs/reports/depth_performance.md]``

On one generated skin light field (``depth.synthetic.lightfield``, 9×9 views of 380² px by
default: Lytro size) it times, each ``--repeat`` times (best wall time kept), in one process:

* **plain WTA** (the reference): the mean over the views of a SAD + absolute-gradient cost
  (Jeon et al.'s terms), 7×7 box aggregation, winner takes all over 33 labels in −1…1 px,
  parabola sub-label (the pipeline's ``plain_wta`` preset: nothing else, no view checks), its
  cost stage on the same batched path as the pipeline's, so the ratio compares methods, not
  implementations.
  A method any depth pipeline should beat on time and accuracy alike, so the pipeline's cost
  is quoted as a multiple of it ("×WTA"), which the machine's load changes far less than the
  seconds;
* **paper** - the default :class:`depth.pipeline.DepthConfig`, cost stage batched in torch on
  each ``--compute`` device (``cpu``; ``cuda`` when torch sees a GPU);
* **paper, 2 expansion cycles** - the default before issue 15's second round (``gc_cycles=2``):
  what the single α-expansion sweep of today's default saves, and that it gives the same result;
* **paper, sinc shift** - the default with the 8-tap Lanczos shift instead of Eq. 5's phase
  shift (``shift_method="sinc"``): the faster shift and what it costs in accuracy;
* with ``--opencv-reference``, **paper, OpenCV cost** - the plane-by-plane cost stage
  (``cost_backend="opencv"``, the reference implementation of the batched one);
* **fresh process** (unless ``--no-fresh``): the default once in a new Python process (a
  subprocess of this one, the light field generated there, torch's import not counted), with
  glibc's malloc defaults (what ``palpate depth`` runs with) and with the opt-in tuning
  (``PALPATE_MALLOC_TUNING=1``, :mod:`depth.estimation.allocator`), with its minor page faults: what a user's first
  run pays, which the runs above hide (they follow the plain WTA in one process).  A hash of each
  disparity map shows that the tuning changes no bit.

The benchmark process itself calls the malloc tuning first, as ``palpate depth`` does (applied only
with ``PALPATE_MALLOC_TUNING=1``; the report says which).

Each run reports wall and CPU seconds per stage, the peak resident memory of the process
during the run (Linux ``VmHWM``, reset before each run), the memory the pipeline estimated
before it started, and the accuracy against the generator's ground truth (MSE×100,
BadPix(0.07)), and the report ends with issue 15's targets against this run.  Torch's import
is timed once on its own and not counted in the runs.  Saves a Markdown report with its JSON
beside it (:func:`depth.report.write_report`; default
``assets/docs/reports/depth_performance.md``).  Seed 11 is the light field the choices were
measured on; another seed (e.g. ``--seed 23``) is held out.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from depth.bench.decode import _reset_peak, _status_mib
from depth.estimation.metrics import disparity_metrics
from depth.pipeline import STAGES, DepthConfig, estimate, estimated_peak_bytes
from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield

__all__ = ["PLAIN_WTA", "plain_wta_config", "run_benchmark", "main"]

#: The plain winner-takes-all reference (see the module docstring).
PLAIN_WTA: dict[str, Any] = {
    "cost": "jeon", "n_labels": 33, "disp_min": -1.0, "disp_max": 1.0, "window_radius": 3, "alpha_mu1": 0.5,
    "cost_filter": False, "graph_cut": False, "hole_filling": False, "subpixel": True, "exclude_bad_views": False,
}


def plain_wta_config(**overrides: Any) -> DepthConfig:
    """The plain WTA reference as a :class:`DepthConfig` (with ``overrides``): the pipeline's own
    ``plain_wta`` preset where it has one (issue 10's definition), else :data:`PLAIN_WTA`."""
    from depth.pipeline import PRESETS, preset

    if "plain_wta" in PRESETS:
        return preset("plain_wta", **overrides)
    return DepthConfig(**{**PLAIN_WTA, **overrides})


def _timed_run(lf, config: DepthConfig, repeat: int) -> dict[str, Any]:
    """Best-of-``repeat`` run of :func:`estimate` with its stages, peak RSS and accuracy."""
    best: dict[str, Any] | None = None
    walls = []
    for _ in range(repeat):
        rss_before = _status_mib("VmRSS")
        reset = _reset_peak()
        start, cpu = time.perf_counter(), time.process_time()
        disparity, _, diag = estimate(lf, config, track_memory=False)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
        walls.append(wall)
        if best is None or wall < best["wall_s"]:
            best = {"wall_s": wall, "cpu_s": cpu, "stages": diag["stages"], "digest": disparity_digest(disparity),
                    "cost_device": diag.get("cost_device"),
                    "peak_rss_mib": _status_mib("VmHWM") if reset else None, "rss_before_mib": rss_before,
                    **disparity_metrics(disparity, lf.ground_truth)}
    best["wall_s_all"] = walls
    best["estimated_peak_mib"] = estimated_peak_bytes(lf, config) / 2**20
    return best


#: Issue 15's targets for the depth pipeline (see :func:`targets`).
TARGET_X_WTA = 1.5
TARGET_WALL_S = 5.0
TARGET_MEMORY_MIB = 1024.0
#: Runs whose MSE agree within this share are "the same accuracy" (float rounding of the
#: batched sums moves a label now and then; repeated runs of one configuration agree to 1e-6).
SAME_ACCURACY_SHARE = 0.05

DEFAULT_RUN = "paper, batched cost (cpu)"
PREVIOUS_RUN = "paper, 2 expansion cycles (previous default)"
SINC_RUN = "paper, sinc shift (8-tap Lanczos)"


def run_benchmark(size: int = 380, n_views: int = 9, seed: int = 11, repeat: int = 1,
                  devices: Sequence[str] = ("cpu",), opencv_reference: bool = False,
                  progress: bool = True, fresh: bool = True) -> dict[str, Any]:
    """Plain WTA, the default pipeline per device, its previous default and the sinc shift
    (and optionally the OpenCV cost path), in one process; then (``fresh``) the default in a
    fresh process with and without the malloc tuning."""
    from depth.estimation.allocator import tune_malloc

    tuning = tune_malloc()
    load_start = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    t0 = time.perf_counter()
    import torch

    torch_import_s = time.perf_counter() - t0
    start = time.perf_counter()
    lf = synthesize_lightfield(SynthConfig(shape=(size, size), n_views=n_views, light="diffuse", seed=seed))
    synth_s = time.perf_counter() - start
    runs: dict[str, dict[str, Any]] = {}
    plan = [("plain WTA (reference)", plain_wta_config(compute="cpu"))]  # beside the default's CPU run
    for device in devices:
        if device == "cuda" and not torch.cuda.is_available():
            continue
        plan.append((f"paper, batched cost ({device})", DepthConfig(compute=device)))
    plan.append((PREVIOUS_RUN, DepthConfig(compute="cpu", gc_cycles=2)))
    plan.append((SINC_RUN, DepthConfig(compute="cpu", shift_method="sinc")))
    if opencv_reference:
        plan.append(("paper, OpenCV cost (plane by plane)", DepthConfig(cost_backend="opencv")))
    for name, config in plan:
        if progress:
            print(f"  {name} ...", file=sys.stderr, flush=True)
        runs[name] = _timed_run(lf, config, repeat)
    reference = runs["plain WTA (reference)"]
    for run in runs.values():
        run["x_wta"] = run["wall_s"] / reference["wall_s"]
        run["x_wta_cpu"] = run["cpu_s"] / reference["cpu_s"]
    fresh_runs: dict[str, dict[str, Any]] = {}
    for name, value in (FRESH_RUNS if fresh else ()):
        if progress:
            print(f"  {name} ...", file=sys.stderr, flush=True)
        run = fresh_process_run(size, n_views, seed, value)
        run["x_wta"] = run["wall_s"] / reference["wall_s"]
        run["x_wta_cpu"] = run["cpu_s"] / reference["cpu_s"]
        fresh_runs[name] = run
    return {"size_px": size, "n_views": n_views, "seed": seed, "repeat": repeat, "synthesis_s": synth_s,
            "torch_import_s": torch_import_s, "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            "load_average_start": load_start, "cpu_count": os.cpu_count(), "runs": runs,
            "malloc_tuning": tuning.applied, "malloc_tuning_reason": tuning.reason, "fresh_runs": fresh_runs}


#: Fresh-process runs: (name, value of PALPATE_MALLOC_TUNING in the subprocess).
FRESH_RUNS = (("fresh process, glibc defaults (palpate depth)", "0"), ("fresh process, malloc tuning (opt-in)", "1"))
#: The fresh-process run that is what ``palpate depth`` does by default.
FRESH_DEFAULT_RUN = FRESH_RUNS[0][0]


def disparity_digest(disparity: "np.ndarray") -> str:
    """SHA-256 (first 16 hex digits) of a disparity map's bytes: equal digests, equal bits."""
    import numpy as np

    return hashlib.sha256(np.ascontiguousarray(disparity).tobytes()).hexdigest()[:16]


def child_run(size: int, n_views: int, seed: int) -> dict[str, Any]:
    """The default configuration once in this (fresh) process, after :func:`tune_malloc` (which
    ``PALPATE_MALLOC_TUNING`` may turn off): wall, CPU, cost stage seconds, minor page faults of
    the run, the peak resident memory of the whole process (Linux ``VmHWM``), the disparity's
    digest and accuracy."""
    import resource

    from depth.estimation.allocator import tune_malloc

    tuning = tune_malloc()
    import torch  # noqa: F401  (imported before the clock starts, as in the parent's runs)

    lf = synthesize_lightfield(SynthConfig(shape=(size, size), n_views=n_views, light="diffuse", seed=seed))
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    start, cpu = time.perf_counter(), time.process_time()
    disparity, _, diag = estimate(lf, DepthConfig(compute="cpu"), track_memory=False)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return {"wall_s": wall, "cpu_s": cpu, "cost_s": diag["stages"]["cost"]["time_s"],
            "cost_cpu_s": diag["stages"]["cost"].get("cpu_s"),
            "minor_faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults,
            "malloc_tuning": tuning.applied, "malloc_tuning_reason": tuning.reason,
            "peak_rss_mib": _status_mib("VmHWM"), "digest": disparity_digest(disparity), **disparity_metrics(disparity, lf.ground_truth)}


def fresh_process_run(size: int, n_views: int, seed: int, tuning: str, timeout_s: float = 900.0) -> dict[str, Any]:
    """:func:`child_run` in a new Python process with ``PALPATE_MALLOC_TUNING=tuning``."""
    from depth.estimation.allocator import MALLOC_TUNING_ENV

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, MALLOC_TUNING_ENV: tuning,
           "PYTHONPATH": os.pathsep.join([str(root)] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
    try:
        done = subprocess.run([sys.executable, "-m", "depth.bench.performance", "--child", "--size", str(size),
                               "--views", str(n_views), "--seed", str(seed)], cwd=root, env=env, capture_output=True,
                              text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"the fresh-process run took more than {timeout_s:g} s and was stopped") from None
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"the fresh-process run failed (exit {done.returncode}): {tail}")
    lines = done.stdout.strip().splitlines()
    if not lines:
        raise RuntimeError("the fresh-process run printed no result")
    return json.loads(lines[-1])


def targets(result: dict[str, Any]) -> list[tuple[str, str, bool | None]]:
    """Issue 15's depth targets against this run: (target, measured, met)."""
    runs = result["runs"]
    wta, default = runs["plain WTA (reference)"], runs.get(DEFAULT_RUN)
    if default is None:
        return []
    load = result.get("load_average_start")
    cores = result.get("cpu_count") or 1
    idle = load is not None and load[0] < 0.5
    crowded = load is not None and load[0] > cores  # more runnable processes than cores
    rows: list[tuple[str, str, bool | None]] = []
    # on a crowded machine the wall-time ratio is the scheduler's as much as the code's: the
    # CPU-time ratio is quoted beside it, and a miss of the wall ratio alone stays undecided
    x_wall, x_cpu = default["x_wta"], default["x_wta_cpu"]
    met = True if x_wall <= TARGET_X_WTA else (None if crowded and x_cpu <= TARGET_X_WTA else False)
    rows.append((f"the default configuration ≤ {TARGET_X_WTA}× the plain WTA of the same run",
                 f"{x_wall:.2f}× in wall time ({default['wall_s']:.2f} s against {wta['wall_s']:.2f} s), "
                 f"{x_cpu:.2f}× in CPU time ({default['cpu_s']:.2f} s against {wta['cpu_s']:.2f} s)", met))
    previous = runs.get(PREVIOUS_RUN)
    if previous is not None:
        same = abs(default["mse_x100"] - previous["mse_x100"]) <= SAME_ACCURACY_SHARE * previous["mse_x100"] + 1e-4
        rows.append(("at the same accuracy (against the previous default, 2 expansion cycles)",
                     f"MSE×100 {default['mse_x100']:.4f} / BadPix(0.07) {default['badpix_007']:.4f} against "
                     f"{previous['mse_x100']:.4f} / {previous['badpix_007']:.4f} (plain WTA: "
                     f"{wta['mse_x100']:.4f} / {wta['badpix_007']:.4f})", same))
    wall = default["wall_s"]
    rows.append((f"under {TARGET_WALL_S:g} s on two idle cores",
                 f"{wall:.2f} s wall, {default['cpu_s']:.2f} s CPU on {cores} cores, load "
                 + (f"{load[0]:.2f}" if load else "?") + " at the start of the run" + ("" if idle else " (not idle: the seconds are the load's too)"),
                 True if wall < TARGET_WALL_S
                 else (False if idle or default["cpu_s"] / cores > TARGET_WALL_S else None)))  # CPU alone exceeds it
    fresh = result.get("fresh_runs", {}).get(FRESH_DEFAULT_RUN)
    if fresh is not None:
        rows.append((f"under {TARGET_WALL_S:g} s in a fresh process (what `palpate depth` pays)",
                     f"{fresh['wall_s']:.2f} s wall, {fresh['cpu_s']:.2f} s CPU ({fresh['x_wta']:.2f}× / "
                     f"{fresh['x_wta_cpu']:.2f}× the plain WTA's wall / CPU time)",
                     True if fresh["wall_s"] < TARGET_WALL_S
                     else (False if idle or fresh["cpu_s"] / cores > TARGET_WALL_S else None)))
    grown = (default["peak_rss_mib"] - default["rss_before_mib"]
             if default.get("peak_rss_mib") and default.get("rss_before_mib") else None)
    fresh_peak = fresh.get("peak_rss_mib") if fresh is not None else None
    rows.append((f"peak memory ≤ {TARGET_MEMORY_MIB:.0f} MiB at Lytro size, estimated before allocation",
                 f"estimated {default['estimated_peak_mib']:.0f} MiB; peak RSS of the whole process "
                 f"{default['peak_rss_mib']:.0f} MiB" + (f" ({grown:.0f} MiB above its start)" if grown else "")
                 + (f"; of the fresh process {fresh_peak:.0f} MiB" if fresh_peak else ""),
                 default["estimated_peak_mib"] <= TARGET_MEMORY_MIB
                 and (default["peak_rss_mib"] or 0) <= TARGET_MEMORY_MIB and (fresh_peak or 0) <= TARGET_MEMORY_MIB))
    return rows


def to_markdown(result: dict[str, Any]) -> str:
    """Tables of the runs: wall / CPU / ×WTA / cost stage / memory / accuracy."""
    from depth.report import markdown_table, target_table

    rows = []
    for name, run in result["runs"].items():
        cost = run["stages"].get("cost", {})
        grown = (run["peak_rss_mib"] - run["rss_before_mib"]) if run["peak_rss_mib"] and run["rss_before_mib"] else None
        rows.append([name, run["wall_s"], run["cpu_s"], run["x_wta"], run.get("x_wta_cpu"), cost.get("time_s"),
                     run["stages"].get("graph_cut", {}).get("time_s"), run["peak_rss_mib"], grown,
                     run["estimated_peak_mib"], run["mse_x100"], run["badpix_007"]])
    text = (f"Generated skin light field: {result['n_views']}×{result['n_views']} views of "
            f"{result['size_px']}² px (seed {result['seed']}, diffuse light), best of {result['repeat']} "
            f"run(s) each, one process; torch {result['torch']} (import {result['torch_import_s']:.2f} s, "
            f"not counted). ×WTA: wall time over the plain WTA's in this run; ×WTA (CPU): the same for the "
            f"CPU time of all threads, which a crowded machine changes less.\n\n")
    text += markdown_table(["run", "wall (s)", "CPU (s)", "×WTA", "×WTA (CPU)", "cost stage (s)", "graph cut (s)",
                            "peak RSS (MiB)", "RSS growth (MiB)", "estimated (MiB)", "MSE×100", "BadPix(0.07)"],
                           rows, digits=3)
    text += ("\nPeak RSS: the whole process (Python, NumPy, OpenCV, torch, the light field and its ground "
             "truth); RSS growth: above what it held before the run; estimated: what the pipeline computed "
             "before allocating (inputs counted twice, cost stage, volumes).\n")
    text += "\nPer stage (wall s):\n\n"
    seen = {s for run in result["runs"].values() for s in run["stages"]}
    stages = [s for s in STAGES if s in seen]
    text += markdown_table(["run"] + stages, [[name] + [run["stages"].get(s, {}).get("time_s") for s in stages]
                                              for name, run in result["runs"].items()], digits=2)
    fresh = result.get("fresh_runs") or {}
    if fresh:
        in_process = result["runs"].get(DEFAULT_RUN, {}).get("digest")
        text += ("\nThe default in a fresh process (a subprocess, light field generated there, torch's import not "
                 "counted): what a user's first `palpate depth` pays. Minor faults: page faults of the run; peak RSS: "
                 "the whole subprocess's (with the tuning, the in-process runs' peaks above also hold what glibc "
                 "kept from the runs before them). "
                 "Same bits: its disparity's SHA-256 against the in-process default run's.\n\n")
        text += markdown_table(["run", "malloc tuning", "wall (s)", "CPU (s)", "×WTA", "×WTA (CPU)", "cost stage (s)",
                                "minor faults", "peak RSS (MiB)", "MSE×100", "same bits"],
                               [[name, "applied" if run["malloc_tuning"] else f"off ({run['malloc_tuning_reason']})",
                                 run["wall_s"], run["cpu_s"], run["x_wta"], run["x_wta_cpu"], run["cost_s"],
                                 run["minor_faults"], run.get("peak_rss_mib"), run["mse_x100"],
                                 "yes" if run["digest"] == in_process else "no"] for name, run in fresh.items()],
                               digits=3)
    text += (f"\nThis process: glibc malloc tuning "
             + ("applied" if result.get("malloc_tuning") else f"not applied ({result.get('malloc_tuning_reason')})")
             + " (depth.estimation.allocator; opt-in: PALPATE_MALLOC_TUNING=1).\n")
    rows = targets(result)
    if rows:
        text += "\nIssue 15's targets against this run (the default configuration, run "
        text += f"\"{DEFAULT_RUN}\"):\n\n" + target_table(rows)
    return text


def add_lytro_scene_options(parser: argparse.ArgumentParser) -> None:
    """``--size`` (view side, px; 380 = Lytro), ``--views`` (per axis) and ``--seed`` of the generated
    Lytro-sized light field that the timing benchmarks share."""
    parser.add_argument("--size", type=int, default=380, help="view side in px (380 = Lytro)")
    parser.add_argument("--views", type=int, default=9, help="views per axis (odd)")
    parser.add_argument("--seed", type=int, default=11, help="generator seed")


def main(argv: list[str] | None = None) -> int:
    from depth.report import add_report_option, command_line, publish_report

    parser = argparse.ArgumentParser(prog="python -m depth.bench.performance", description=__doc__.splitlines()[0])
    add_lytro_scene_options(parser)
    parser.add_argument("--repeat", type=int, default=1, help="runs per configuration (the best is kept)")
    parser.add_argument("--compute", nargs="+", default=["cpu", "cuda"], choices=("cpu", "cuda"),
                        help="devices of the batched cost stage (cuda skipped without a GPU)")
    parser.add_argument("--opencv-reference", action="store_true",
                        help="also run the plane-by-plane OpenCV cost path (about 10 s more)")
    parser.add_argument("--no-fresh", action="store_true",
                        help="skip the two fresh-process runs of the default (with and without the malloc tuning)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # one fresh-process run, JSON out
    add_report_option(parser, "depth_performance.md")
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(child_run(args.size, args.views, args.seed)))
        return 0
    if args.size < 40 or args.views < 3 or args.views % 2 == 0 or args.repeat < 1:
        parser.error("--size must be >= 40, --views odd >= 3, --repeat >= 1")
    result = run_benchmark(args.size, args.views, args.seed, args.repeat, args.compute, args.opencv_reference,
                           fresh=not args.no_fresh)
    text = to_markdown(result)
    publish_report(args.report, "Depth performance", text, result,
                          command=command_line("python -m depth.bench.performance", argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
