"""Benchmarks of the servo loop: per-tick compute time, and real-time pacing against references.

Run as ``palpate bench-servo [--realtime-s S] [--compute-s S] [--out DIR] [--report FILE.md]`` or
``python -m palpation.bench``.  Prints a table, writes ``bench-servo.json`` into ``--out`` and the
Markdown report (command, date, machine, load; JSON beside it) that ``assets/docs/`` links to,
by default ``assets/docs/reports/bench_servo.md``.  Not a test: the numbers depend on the machine.

Compute
    A simulated raster over the bundled heightfield; per tick, the time from ``read`` to
    ``write_force`` (``compute_s`` in the trace, *including the simulated device's physics*),
    and, replayed over the same stylus path, each stage on its own: surface evaluation, the
    contact model, passivity controller, safety envelope, trace append, and a whole
    ``ServoLoop.step`` against a device whose read/write cost nothing.
Real-time pacing (``--realtime-s`` seconds each, one after the other, same process)
    1. an *empty pacing loop*: :class:`~palpation.servo.RealTimeClock` with no work;
    2. the *servo loop*: the simulated stylus on the real-time clock, inside
       :func:`~palpation.servo.realtime_context` (gc off, SCHED_FIFO when allowed);
    3. a *C pacing loop*: the same hybrid sleep+spin schedule compiled with the system C
       compiler (``cc``) and called through ctypes -- the machine's own jitter, free of
       CPython (skipped with a note when no compiler is found);
    4. a *C busy-wait*: the same C loop spinning through the whole period (never sleeping),
       the best pacing this machine can give.
    Each reports the period (median, p1, p99, max) and the lateness (median, p99, max, share
    of ticks later than 0.5 ms and than the 5 ms watchdog).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["bench_compute", "bench_realtime", "run_benchmarks", "report_body", "main", "add_arguments", "run"]

#: Stages of the compute benchmark, in the order of the tables.
_COMPUTE_LABELS = {"tick_with_sim_device_us": "tick incl. simulated device", "servo_step_us": "ServoLoop.step (null device)",
                   "render_contact_us": "  contact model", "surface_eval_us": "  surface evaluation",
                   "passivity_us": "  passivity controller", "safety_us": "  safety envelope",
                   "trace_append_us": "  trace append"}
#: Loops of the real-time benchmark, in the order of the tables.
_PACING_LABELS = {"empty_pacing_loop": "empty pacing loop (Python)", "servo_loop": "servo loop",
                  "c_pacing_loop": "C pacing loop (same schedule, cc -O2)", "c_busy_wait": "C busy-wait (never sleeps)"}

_C_PACER = r"""
#include <time.h>
static double now(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return ts.tv_sec + ts.tv_nsec * 1e-9; }
int pace(int n, double period, double spin, double *lateness, double *stamps) {
    double t0 = now();
    for (int k = 0; k < n; k++) {
        double deadline = t0 + k * period;
        double rem = deadline - now() - spin;
        if (rem > 0) {
            struct timespec ts; ts.tv_sec = (time_t)rem; ts.tv_nsec = (long)((rem - (double)ts.tv_sec) * 1e9);
            nanosleep(&ts, 0);
        }
        double t;
        while ((t = now()) < deadline) { }
        lateness[k] = t - deadline;
        stamps[k] = t;
        if (t - deadline > period) t0 = t - k * period;  /* no burst catch-up, as the Python clock */
    }
    return 0;
}
"""


def _stats_us(values: np.ndarray) -> dict:
    values = np.asarray(values, dtype=np.float64) * 1e6
    if values.size == 0:
        return {}
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99)),
            "max": float(values.max()), "n": int(values.size)}


def _timed(fn, args_list) -> np.ndarray:
    """Per-call wall time (s) of ``fn(*args)`` for each args tuple."""
    clock = time.perf_counter_ns
    out = np.empty(len(args_list))
    for k, args in enumerate(args_list):
        t0 = clock()
        fn(*args)
        out[k] = clock() - t0
    return out * 1e-9


class _NullDevice:
    """Replays recorded positions; read and write cost (almost) nothing."""

    def __init__(self, info, positions, velocities):
        from devices.base import DeviceState

        self.info = info
        self._states = [DeviceState(k * 1e-3, p, v) for k, (p, v) in enumerate(zip(positions, velocities))]
        self._k = 0

    def read(self):
        state = self._states[self._k % len(self._states)]
        self._k += 1
        return state

    def write_force(self, force):
        pass

    def zero(self):
        pass


def bench_compute(hf=None, seconds: float = 6.0) -> dict:
    """Per-tick compute times (µs): whole tick with the sim device, and each stage replayed."""
    from depth.estimation.heightfield import load_heightfield
    from palpation.passivity import PassivityController
    from palpation.render import FREE, RenderParams, render_contact
    from palpation.safety import SafetyEnvelope, SafetyParams
    from palpation.samples import sample_heightfield_path
    from palpation.servo import ServoLoop
    from palpation.simulate import simulate
    from palpation.trace import COLUMNS, TraceRecorder

    hf = hf if hf is not None else load_heightfield(sample_heightfield_path())
    sim = simulate(hf, "raster", duration_s=seconds, record_timing=True)
    trace, scene, surface = sim.trace, sim.scene, sim.surface
    s, zs = scene.scale, scene.z_scale
    origin = np.asarray(scene.origin_m)
    positions = trace.vec("device", "m") * [s, s, zs] + origin
    velocities = trace.vec("velocity", "m_s") * [s, s, zs]
    pos = [tuple(p) for p in positions.tolist()]
    vel = [tuple(v) for v in velocities.tolist()]
    params = RenderParams()

    results = {"ticks": len(trace), "tick_with_sim_device_us": _stats_us(trace["compute_s"])}
    results["surface_eval_us"] = _stats_us(_timed(surface.height_gradient, [(p[0], p[1]) for p in pos]))

    proxies = [FREE]
    for p, v in zip(pos, vel):
        proxies.append(render_contact(surface, p, v, proxies[-1], params)[1])
    results["render_contact_us"] = _stats_us(
        _timed(render_contact, [(surface, p, v, proxies[k], params) for k, (p, v) in enumerate(zip(pos, vel))]))

    pc = PassivityController(1e-3, 5.0)
    forces = trace.vec("force", "n").tolist()

    def pc_tick(p, f, proxy, v):
        pc.observe(p[0], p[1], p[2], f, proxy, params.stiffness_n_per_m)
        return pc.force(*v)

    results["passivity_us"] = _stats_us(_timed(pc_tick, [(p, tuple(forces[k]), proxies[k + 1], vel[k])
                                                         for k, p in enumerate(pos)]))
    env = SafetyEnvelope(SafetyParams(), 3.3, 1e-3)
    rforces = trace.vec("render_force", "n").tolist()
    results["safety_us"] = _stats_us(_timed(env.filter, [tuple(f) for f in rforces]))
    recorder = TraceRecorder(capacity=len(pos) + 16)
    row = tuple(float(k) for k in range(len(COLUMNS)))
    results["trace_append_us"] = _stats_us(_timed(recorder.append, [(row,)] * len(pos)))

    loop = ServoLoop(_NullDevice(sim.device.info, positions, velocities), surface, params, scene=scene,
                     recorder=TraceRecorder(capacity=len(pos) + 16))
    results["servo_step_us"] = _stats_us(_timed(loop.step, [(k * 1e-3, 0.0) for k in range(len(pos))]))
    return results


def _period_stats(stamps: np.ndarray, lateness: np.ndarray, watchdog_s: float = 5e-3) -> dict:
    periods = np.diff(stamps)
    return {
        "ticks": int(len(lateness)),
        "period_ms": {"median": float(np.median(periods) * 1e3), "p1": float(np.percentile(periods, 1) * 1e3),
                      "p99": float(np.percentile(periods, 99) * 1e3), "max": float(periods.max() * 1e3)},
        "lateness_ms": {"median": float(np.median(lateness) * 1e3), "p99": float(np.percentile(lateness, 99) * 1e3),
                        "max": float(lateness.max() * 1e3)},
        "late_over_0_5ms_percent": float(np.mean(lateness > 5e-4) * 100),
        "late_over_watchdog_percent": float(np.mean(lateness > watchdog_s) * 100),
    }


def _compile_pacer() -> tuple[ctypes.CDLL | None, str]:
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None, "no C compiler found"
    folder = Path(tempfile.mkdtemp(prefix="palpate-bench-"))
    src, lib = folder / "pace.c", folder / "pace.so"
    src.write_text(_C_PACER)
    proc = subprocess.run([compiler, "-O2", "-shared", "-fPIC", "-o", str(lib), str(src)], capture_output=True, text=True)
    if proc.returncode != 0:
        return None, f"C compile failed: {proc.stderr.strip()[:200]}"
    library = ctypes.CDLL(str(lib))
    library.pace.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_double,
                             ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double)]
    return library, f"compiled with {compiler}"


def bench_realtime(seconds: float = 3.0, period_s: float = 1e-3, spin_s: float = 3e-4, hf=None) -> dict:
    """Period and lateness of: an empty pacing loop, the servo loop, and the C pacing loop."""
    from depth.estimation.heightfield import load_heightfield
    from palpation.samples import sample_heightfield_path
    from palpation.servo import RealTimeClock, realtime_context
    from palpation.simulate import simulate

    n = int(round(seconds / period_s))
    out: dict = {"seconds_each": seconds, "period_s": period_s, "spin_s": spin_s}

    clock = RealTimeClock(period_s, spin_s)
    stamps, late = np.empty(n), np.empty(n)
    with realtime_context() as info:
        out["scheduler"] = info["scheduler"]
        clock.start()
        for k in range(n):
            late[k] = clock.wait()[1]
            stamps[k] = time.perf_counter()
    out["empty_pacing_loop"] = _period_stats(stamps, late)

    class _LoggingClock(RealTimeClock):
        def start(self):
            self.stamps = []
            super().start()

        def wait(self):
            result = super().wait()
            self.stamps.append(time.perf_counter())
            return result

    hf = hf if hf is not None else load_heightfield(sample_heightfield_path())
    logging_clock = _LoggingClock(period_s, spin_s)
    sim = simulate(hf, "raster", duration_s=max(seconds, 1.7), clock=logging_clock)
    lateness = sim.trace["lateness_s"]
    out["servo_loop"] = _period_stats(np.asarray(logging_clock.stamps[: len(lateness)]), lateness)
    out["servo_loop"]["watchdog_trips"] = sim.result.watchdog_trips

    library, note = _compile_pacer()
    out["c_pacer_note"] = note
    if library is not None:
        c_late = (ctypes.c_double * n)()
        c_stamps = (ctypes.c_double * n)()
        for key, spin in (("c_pacing_loop", spin_s), ("c_busy_wait", 2 * period_s)):  # spin >= period: never sleeps
            with realtime_context():
                library.pace(n, period_s, spin, c_late, c_stamps)
            out[key] = _period_stats(np.ctypeslib.as_array(c_stamps).copy(), np.ctypeslib.as_array(c_late).copy())
    return out


def run_benchmarks(realtime_s: float = 3.0, compute_s: float = 6.0) -> dict:
    """All benchmarks; returns the JSON-ready result."""
    return {
        "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0], "cpus": os.cpu_count(),
                    "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None},
        "compute": bench_compute(seconds=compute_s),
        "realtime": bench_realtime(seconds=realtime_s) if realtime_s > 0 else None,
    }


def format_table(result: dict) -> str:
    """The human-readable table of :func:`run_benchmarks`' result."""
    lines = [f"servo benchmark, {result['date']}, {result['machine']['cpus']} CPUs, "
             f"load {', '.join(f'{x:.1f}' for x in result['machine']['load_average'] or [])}",
             "", f"{'per-tick compute (µs)':<34}{'median':>9}{'p99':>9}{'max':>9}"]
    for key, label in _COMPUTE_LABELS.items():
        st = result["compute"][key]
        lines.append(f"{label:<34}{st['median']:>9.1f}{st['p99']:>9.1f}{st['max']:>9.0f}")
    rt = result.get("realtime")
    if rt:
        lines += ["", f"real-time pacing, {rt['seconds_each']:g} s each, scheduler: {rt['scheduler']}",
                  f"{'loop':<20}{'period med':>11}{'p1':>7}{'p99':>7}{'max':>8}{'late med':>10}{'p99':>7}{'max':>8}"
                  f"{'>0.5ms':>8}{'>5ms':>7}"]
        for key, label in _PACING_LABELS.items():
            if key not in rt:
                lines.append(f"{label:<20}  ({rt.get('c_pacer_note', 'not run')})")
                continue
            p, la = rt[key]["period_ms"], rt[key]["lateness_ms"]
            lines.append(f"{label:<20}{p['median']:>11.3f}{p['p1']:>7.3f}{p['p99']:>7.3f}{p['max']:>8.2f}"
                         f"{la['median']:>10.3f}{la['p99']:>7.3f}{la['max']:>8.2f}"
                         f"{rt[key]['late_over_0_5ms_percent']:>7.2f}%{rt[key]['late_over_watchdog_percent']:>6.2f}%")
        lines.append("(milliseconds; lateness = how late a tick started against its schedule)")
    return "\n".join(lines)


def report_body(result: dict) -> str:
    """The Markdown tables of :func:`run_benchmarks`' result (the body of the report)."""
    from depth.report import markdown_table

    compute = result["compute"]
    parts = [f"Per-tick compute time (µs) over {compute['ticks']} ticks of a simulated raster stroke on the bundled "
             "heightfield: the whole tick with the simulated device (its physics included), then each stage "
             "replayed on its own over the same stylus path.\n",
             markdown_table(["stage", "median", "p99", "max"],
                            [[label.strip(), compute[key]["median"], compute[key]["p99"], compute[key]["max"]]
                             for key, label in _COMPUTE_LABELS.items()], digits=1)]
    rt = result.get("realtime")
    if rt:
        rows = []
        for key, label in _PACING_LABELS.items():
            if key not in rt:
                rows.append([f"{label} ({rt.get('c_pacer_note', 'not run')})"] + [None] * 8)
                continue
            p, la = rt[key]["period_ms"], rt[key]["lateness_ms"]
            rows.append([label, p["median"], p["p1"], p["p99"], p["max"], la["p99"], la["max"],
                         rt[key]["late_over_0_5ms_percent"], rt[key]["late_over_watchdog_percent"]])
        trips = rt["servo_loop"].get("watchdog_trips")
        parts += [f"\nReal-time pacing at {1 / rt['period_s']:.0f} Hz, {rt['seconds_each']:g} s each, one after the "
                  f"other in one process; scheduler: {rt['scheduler']}.  Milliseconds; lateness = how late a tick "
                  f"started against its schedule; the servo loop's 5 ms watchdog tripped {trips} times.\n",
                  markdown_table(["loop", "period median", "p1", "p99", "max", "lateness p99", "max",
                                  "late > 0.5 ms (%)", "late > 5 ms (%)"], rows)]
    return "\n".join(parts)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``palpate bench-servo``."""
    from depth.report import add_report_option

    parser.add_argument("--realtime-s", type=float, default=3.0, help="seconds of each real-time loop (0: skip)")
    parser.add_argument("--compute-s", type=float, default=6.0, help="simulated seconds for the compute benchmark")
    parser.add_argument("--out", default="palpation-out", help="folder for bench-servo.json (default palpation-out/)")
    add_report_option(parser, "bench_servo.md")


def run(args: argparse.Namespace) -> int:
    """Run the benchmarks, print the table, save the JSON."""
    from depth.fileio import atomic_write

    if not (args.realtime_s >= 0 and args.compute_s > 1.7):
        raise ValueError("--realtime-s must be >= 0 and --compute-s > 1.7")
    result = run_benchmarks(args.realtime_s, args.compute_s)
    print(format_table(result))
    path = Path(args.out) / "bench-servo.json"
    with atomic_write(path, "w") as fh:
        json.dump(result, fh, indent=2)
    from depth.report import write_report

    command = f"palpate bench-servo --realtime-s {args.realtime_s:g} --compute-s {args.compute_s:g}"
    md, js = write_report(args.report, "Servo loop: per-tick compute time and real-time pacing", report_body(result),
                          result, command=command)
    print(f"wrote {path}, {md} and {js}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m palpation.bench``."""
    parser = argparse.ArgumentParser(prog="python -m palpation.bench", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
