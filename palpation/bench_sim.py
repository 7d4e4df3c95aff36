"""Simulation speed: ``palpate --sim`` against real time, each figure beside a reference of the same run.

``python -m palpation.bench_sim [--lines 20] [--repeat 3] [--report assets/docs/reports/sim_performance.md]``

Measured in one process (best of ``--repeat``):

* **the loop alone**: ``ServoLoop.run`` with the simulated stylus on the simulated clock, the
  trace recorder attached, exactly as ``palpate --sim --lines N`` runs it (the heightfield,
  surface and device built beforehand): its simulated seconds over its wall seconds ("× real
  time") and its wall time per tick;
* **ServoLoop.step** with the simulated device, each call timed (``perf_counter_ns``): median
  and 99th percentile in µs;
* the reference, **a null tick**: the same ``SimulatedClock`` loop calling a function that
  does nothing, per tick - what the loop machinery costs before any work;
* **the whole command**: ``python -m palpation --sim --lines N --no-plot`` in a fresh
  interpreter (start-up, imports, the loop, metrics, ``trace.npz``/``trace.csv``/
  ``summary.json``): simulated seconds over wall seconds.

Writes a Markdown report with its JSON beside it (:func:`depth.report.write_report`; default
``assets/docs/reports/sim_performance.md``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["bench_loop", "bench_command", "run_benchmark", "main"]


def _session(lines: int):
    from palpation.cli import build_parser
    from palpation.commands.run import build_session

    parser, _ = build_parser(["--sim"])
    args = parser.parse_args(["--sim", "--lines", str(lines), "--no-plot"])
    return build_session(args)


def _loop(session):
    from palpation.servo import ServoLoop
    from palpation.trace import TraceRecorder

    device = session["device"]
    expected = device.schedule.duration_s
    recorder = TraceRecorder(capacity=int(expected / device.info.period_s) + 16)
    return ServoLoop(device, session["surface"], session["render_params"], scene=session["scene"],
                     recorder=recorder), recorder


def bench_loop(lines: int = 20, repeat: int = 3) -> dict:
    """The loop alone, per-step times and the null tick (see the module docstring)."""
    import warnings

    from palpation.servo import SimulatedClock

    best = None
    for _ in range(repeat):
        session = _session(lines)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loop, recorder = _loop(session)
        device = session["device"]
        with device:
            start = time.perf_counter()
            result = loop.run(SimulatedClock(device.info.period_s))
            wall = time.perf_counter() - start
        ticks = result.ticks
        simulated = ticks * device.info.period_s
        if best is None or wall < best["loop_wall_s"]:
            best = {"ticks": ticks, "simulated_s": simulated, "loop_wall_s": wall,
                    "loop_x_realtime": simulated / wall, "loop_us_per_tick": wall / ticks * 1e6}
    # every step timed on its own, on a fresh device over the same stroke
    session = _session(lines)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loop, _ = _loop(session)
    device = session["device"]
    clock_ns = time.perf_counter_ns
    times = np.empty(best["ticks"], np.int64)
    period = device.info.period_s
    with device:
        loop._timing = False
        drain = getattr(loop, "drain_recorder", None)  # between ticks, as ServoLoop.run does
        for k in range(best["ticks"]):
            t0 = clock_ns()
            loop.step(k * period, 0.0)
            times[k] = clock_ns() - t0
            if drain is not None:
                drain()
    step_us = times * 1e-3
    best.update(step_median_us=float(np.median(step_us)), step_p99_us=float(np.percentile(step_us, 99)))
    # the reference: the same clock loop around a function that does nothing
    null_best = None
    for _ in range(repeat):
        clock = SimulatedClock(period)

        def nothing(t_s: float, lateness_s: float) -> bool:
            return True

        clock.start()
        start = time.perf_counter()
        for _ in range(best["ticks"]):
            t_s, late = clock.wait()
            nothing(t_s, late)
        wall = time.perf_counter() - start
        null_best = wall if null_best is None else min(null_best, wall)
    best["null_tick_us"] = null_best / best["ticks"] * 1e6
    best["loop_over_null_tick"] = best["loop_us_per_tick"] / best["null_tick_us"]
    return best


def bench_command(lines: int = 20, repeat: int = 3) -> dict:
    """``python -m palpation --sim --lines N --no-plot`` in a fresh interpreter, best of ``repeat``."""
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    walls = []
    summary = {}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(repeat):
            start = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "palpation", "--sim", "--lines", str(lines), "--no-plot",
                                   "--out", folder], capture_output=True, text=True, env=env, cwd=folder, check=False)
            walls.append(time.perf_counter() - start)
            if done.returncode != 0:
                raise RuntimeError(f"palpate --sim failed:\n{done.stderr[-2000:]}")
        summary = json.loads((Path(folder) / "summary.json").read_text())
    simulated = float(summary["duration_s"])
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True, env=env)
    python_s = time.perf_counter() - start
    return {"command": f"python -m palpation --sim --lines {lines} --no-plot", "simulated_s": simulated,
            "wall_s_best": min(walls), "wall_s_all": walls, "x_realtime": simulated / min(walls),
            "bare_python_start_s": python_s}


def run_benchmark(lines: int = 20, repeat: int = 3) -> dict:
    load = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    return {"lines": lines, "repeat": repeat, "load_average_start": load, "loop": bench_loop(lines, repeat),
            "whole_command": bench_command(lines, repeat)}


def to_markdown(result: dict) -> str:
    from depth.report import markdown_table

    loop, cmd = result["loop"], result["whole_command"]
    rows = [
        ["the loop alone (ServoLoop.run, sim stylus, recorder)", f"{loop['loop_x_realtime']:.1f}× real time",
         f"{loop['loop_us_per_tick']:.1f} µs per tick, {loop['loop_over_null_tick']:.0f}× the null tick"],
        ["ServoLoop.step with the simulated device", f"{loop['step_median_us']:.1f} µs median",
         f"p99 {loop['step_p99_us']:.1f} µs"],
        ["reference: null tick (SimulatedClock loop, no work)", f"{loop['null_tick_us']:.3f} µs per tick", ""],
        [f"whole command: `{cmd['command']}`", f"{cmd['x_realtime']:.1f}× real time",
         f"{cmd['simulated_s']:.2f} s simulated in {cmd['wall_s_best']:.2f} s (bare `python -c pass`: "
         f"{cmd['bare_python_start_s']:.2f} s)"],
    ]
    from depth.report import target_table

    return (f"{loop['ticks']} ticks ({loop['simulated_s']:.2f} s simulated) of a {result['lines']}-line raster over "
            f"the bundled heightfield; best of {result['repeat']}.\n\n"
            + markdown_table(["what", "figure", "detail"], rows)
            + "\nIssue 15's targets against this run:\n\n" + target_table(targets(result)))


#: Issue 15's targets: the whole command and the loop alone against real time, one step.
TARGET_COMMAND_X = 10.0
TARGET_LOOP_X = 50.0
TARGET_STEP_US = 20.0


def targets(result: dict) -> list[tuple[str, str, bool | None]]:
    """Issue 15's simulation targets against this run: (target, measured, met).  Wall-clock
    figures that miss a target on a loaded machine (1-minute load average at least 1 at the
    start) are undecided rather than failed; the step's median is far less sensitive to load."""
    loop, cmd = result["loop"], result["whole_command"]
    load = result.get("load_average_start")
    loaded = load is not None and load[0] >= 1.0
    note = f" (load {load[0]:.2f} at the start)" if load else ""

    def verdict(ok: bool) -> bool | None:
        return True if ok else (None if loaded else False)

    return [
        (f"`{cmd['command']}` ≥ {TARGET_COMMAND_X:g}× real time, start-up and files included",
         f"{cmd['x_realtime']:.1f}×{note}", verdict(cmd["x_realtime"] >= TARGET_COMMAND_X)),
        (f"the loop alone ≥ {TARGET_LOOP_X:g}× real time", f"{loop['loop_x_realtime']:.1f}×{note}",
         verdict(loop["loop_x_realtime"] >= TARGET_LOOP_X)),
        (f"`ServoLoop.step` with the simulated device ≤ {TARGET_STEP_US:g} µs median",
         f"{loop['step_median_us']:.2f} µs{note}", loop["step_median_us"] <= TARGET_STEP_US),
    ]


def main(argv: list[str] | None = None) -> int:
    from depth.report import add_report_option, command_line, publish_report

    parser = argparse.ArgumentParser(prog="python -m palpation.bench_sim", description=__doc__.splitlines()[0])
    parser.add_argument("--lines", type=int, default=20, help="raster lines of the stroke (default 20)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each measurement (the best is kept)")
    add_report_option(parser, "sim_performance.md")
    args = parser.parse_args(argv)
    if args.lines < 1 or args.repeat < 1:
        parser.error("--lines and --repeat must be >= 1")
    result = run_benchmark(args.lines, args.repeat)
    text = to_markdown(result)
    publish_report(args.report, "Simulation performance", text, result,
                          command=command_line("python -m palpation.bench_sim", argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
