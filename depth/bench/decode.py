"""Decode benchmark: time and peak memory of decoding a full-size first-generation raw image.

``python -m depth.bench.decode [--size 3280] [--repeat 3] [--demosaic lenslet EA] [--report FILE.md]``

A 13x13-view textured light field (wider than the lenslet disc sees) is rendered through a synthetic F01-like lenslet array
(:mod:`depth.synthetic.lenslet`, 3280x3280 by default); the raw and white images are handed to a
fresh child process, which measures (1) the lenslet-grid fit on the white image, (2) the decode
with the fitted grid (:func:`depth.lightfield.decode.decode_lenslet`): the first call (which also builds
the per-grid lenslet label map, cached like the grid) and the best of ``--repeat``, and the
process's peak resident memory (``ru_maxrss``) and peak traced numpy allocations
(``tracemalloc``) during the decode, and - the in-run reference the decode is quoted against
(a loaded machine changes the ratio less than the seconds) - OpenCV's edge-aware demosaic of the
same raw, best of ``--repeat``; once per ``--demosaic`` (default: the decoder's own lenslet-aware
demosaic and OpenCV's edge-aware one, on the same raw).  Prints a table and writes the Markdown
report (default ``assets/docs/reports/bench_decode.md``) with its JSON beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["main", "report_body", "run_benchmark"]


def _status_mib(field: str) -> float | None:
    """``VmRSS``/``VmHWM`` of this process from /proc (Linux), MiB; None elsewhere."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _reset_peak() -> bool:
    """Reset the kernel's resident-memory high-water mark (VmHWM) of this process (Linux)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _child(path: Path, repeat: int, demosaic: str) -> dict:
    import tracemalloc

    from depth.lightfield.decode import DecodeOptions, decode_lenslet
    from depth.lightfield.lenslet_grid import fit_lenslet_grid

    with np.load(path) as data:
        raw, white = data["raw"], data["white"]
        camera = json.loads(str(data["camera_json"]))
    t0 = time.perf_counter()
    grid = fit_lenslet_grid(white)
    fit_s = time.perf_counter() - t0
    rss_loaded = _status_mib("VmRSS")
    reset = _reset_peak()
    times = []
    tracemalloc.start()
    cpu_times = []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        lf = decode_lenslet(raw, white, bayer=camera["bayer"], black=camera["black"],
                            white_level=camera["white_level"], grid=grid, options=DecodeOptions(demosaic=demosaic))
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
        if _ < repeat - 1:
            del lf
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # the in-run reference: OpenCV's edge-aware demosaic of the same raw, best of the repeats
    from depth.lightfield.demosaic import demosaic_opencv

    mosaic = (raw.astype(np.float32) - np.float32(camera["black"])) / np.float32(camera["white_level"] - camera["black"])
    reference = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        demosaic_opencv(mosaic, camera["bayer"], "EA")
        reference.append(time.perf_counter() - t0)
    del mosaic
    # ru_maxrss survives exec (it would report the parent's synthesis); VmHWM does not
    rss_peak = _status_mib("VmHWM") if reset else None
    if rss_peak is None:
        rss_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"grid_fit_s": fit_s, "decode_s_best": min(times), "decode_s_all": times, "decode_cpu_s_best": min(cpu_times),
            "opencv_demosaic_s_best": min(reference), "decode_over_opencv_demosaic": min(times) / min(reference),
            "rss_after_load_mib": rss_loaded, "rss_peak_mib": rss_peak,
            "numpy_traced_peak_mib": traced_peak / 2 ** 20, "output_shape": list(lf.views.shape),
            "pitch_px": grid.pitch_px, "pitch_true_px": camera["pitch_px"], "grid_residual_px": grid.residual_px,
            "n_peaks": grid.n_peaks}


def run_benchmark(size: int = 3280, repeat: int = 3, seed: int = 0, demosaic: str | Sequence[str] = "lenslet") -> dict:
    """Synthesise a ``size`` x ``size`` raw, decode it in a child process per demosaic, return the numbers.

    With one ``demosaic`` name the result is that run's; with several, ``{"runs": {name: run}}`` plus the
    synthesis facts, every run on the same raw.
    """
    from dataclasses import asdict

    from depth.synthetic.lenslet import SynthCamera, synthesise_raw, textured_lightfield

    load_start = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    camera = SynthCamera(height=size, width=size, noise=0.002, seed=seed)
    rows = int(size / (camera.pitch_px * np.sqrt(3) / 2)) + 8
    t0 = time.perf_counter()
    views = textured_lightfield(13, rows, rows, disparity=0.3, seed=seed)
    synthetic = synthesise_raw(views, camera)
    synth_s = time.perf_counter() - t0
    del views
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "raw.npz"
        np.savez(path, raw=synthetic.raw, white=synthetic.white, camera_json=np.asarray(json.dumps(asdict(camera))))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                                           os.environ.get("PYTHONPATH", "")]))
        runs = {}
        for name in ([demosaic] if isinstance(demosaic, str) else list(demosaic)):
            done = subprocess.run([sys.executable, "-m", "depth.bench.decode", "--child", str(path), "--repeat",
                                   str(repeat), "--demosaic", name],
                                  capture_output=True, text=True, env=env, check=False)
            if done.returncode != 0:
                raise RuntimeError(f"decode benchmark child failed:\n{done.stderr[-2000:]}")
            runs[name] = json.loads(done.stdout.strip().splitlines()[-1])
            runs[name]["demosaic"] = name
    facts = dict(size=size, synthesis_s=synth_s, repeat=repeat, pitch_true_px=camera.pitch_px,
                 python=platform.python_version(), machine=platform.machine(), cpus=os.cpu_count(),
                 omp_num_threads=os.environ.get("OMP_NUM_THREADS"), date=time.strftime("%Y-%m-%d"),
                 load_average_start=load_start)
    if isinstance(demosaic, str):
        return {**runs[demosaic], **facts}
    return {"runs": runs, **facts}


#: Rows of the report: label, key of a run's result, unit.
_REPORT_ROWS = (("lenslet-grid fit on the white image (once per white image, cached)", "grid_fit_s", "s"),
                ("first decode (also builds the per-grid lenslet label map, cached)", "decode_first_s", "s"),
                ("decode, best of the repeats", "decode_s_best", "s"),
                ("CPU time of that decode, all threads (the decode runs its strips on every core)", "decode_cpu_s_best",
                 "s"),
                ("reference: OpenCV's edge-aware demosaic of the same raw, best (same process)",
                 "opencv_demosaic_s_best", "s"),
                ("decode / the reference", "decode_over_opencv_demosaic", "×"),
                ("resident memory before the decode (inputs + libraries)", "rss_after_load_mib", "MiB"),
                ("peak resident memory during the decode", "rss_peak_mib", "MiB"),
                ("peak numpy allocations in the decode", "numpy_traced_peak_mib", "MiB"),
                ("lenslets found (grid peaks)", "n_peaks", ""),
                ("fitted pitch (px)", "pitch_px", ""))


def report_body(result: dict) -> str:
    """The Markdown table of a multi-demosaic :func:`run_benchmark` result: one column per demosaic."""
    from depth.report import markdown_table

    runs = result["runs"]
    for run in runs.values():
        run["decode_first_s"] = run["decode_s_all"][0]
    names = list(runs)
    rows = [[f"{label} ({unit})" if unit else label] + [runs[n][key] for n in names] for label, key, unit in _REPORT_ROWS]
    shape = next(iter(runs.values()))["output_shape"]
    text = (f"Synthetic first-generation (F01-like) raw of {result['size']}x{result['size']} px, lenslet pitch "
            f"{result['pitch_true_px']} px, decoded in a fresh child process per demosaic "
            f"(`OMP_NUM_THREADS={result['omp_num_threads']}`), {result['repeat']} decode(s) each; output "
            f"{shape[0]}x{shape[1]} views of {shape[2]}x{shape[3]} px.  Synthesis ({result['synthesis_s']:.1f} s) is not "
            "part of the decode.\n\n"
            + markdown_table(["step"] + [f"`demosaic={n}`" for n in names], rows, digits=2))
    rows = targets(result)
    if rows:
        from depth.report import target_table

        text += "\nIssue 15's target against this run:\n\n" + target_table(rows)
    return text


#: Issue 15's target: a 3280² raw decoded in this many seconds once the grid is cached.
TARGET_DECODE_S = 2.0


def targets(result: dict) -> list[tuple[str, str, bool | None]]:
    """Issue 15's decode target against this run (the default, lenslet-aware demosaic)."""
    run = result["runs"].get("lenslet")
    if run is None or result["size"] != 3280:
        return []
    load = result.get("load_average_start")
    best = run["decode_s_best"]
    loaded = load is not None and load[0] >= 1.0
    met = True if best <= TARGET_DECODE_S else (None if loaded else False)
    return [(f"decode of a 3280² raw ≤ {TARGET_DECODE_S:g} s after the grid is cached (default demosaic)",
             f"{best:.2f} s best of {result['repeat']} ({run['decode_cpu_s_best']:.2f} s CPU), load "
             f"{load[0] if load else '?'} at the start", met)]


def main(argv: list[str] | None = None) -> int:
    from depth.report import add_report_option, command_line, publish_report

    parser = argparse.ArgumentParser(prog="python -m depth.bench.decode", description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=3280, help="sensor side in pixels (3280 = Lytro F01)")
    parser.add_argument("--repeat", type=int, default=3, help="decodes timed (the best is reported)")
    add_report_option(parser, "bench_decode.md")
    parser.add_argument("--demosaic", default=["lenslet", "EA"], nargs="+", choices=("lenslet", "EA", "bilinear"),
                        help="demosaicing of the decoder, one run each (default: lenslet EA; see depth.lightfield.decode)")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(_child(Path(args.child), args.repeat, args.demosaic[0])))
        return 0
    if args.size < 200:
        parser.error("--size must be at least 200 pixels")
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    demosaics = list(dict.fromkeys(args.demosaic))
    result = run_benchmark(args.size, args.repeat, demosaic=demosaics)
    body = report_body(result)
    publish_report(args.report, "Raw lenslet decode: time and peak memory", body, result,
                          command=command_line("python -m depth.bench.decode", argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
