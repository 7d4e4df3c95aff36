"""Start-up cost of a live session: preparing the touchable surface of large fine maps.

``python -m palpation.bench_surface [--sizes 500 1000 2000] [--spacing-um 30] [--report FILE.md]``

Before the first tick, a live session (``palpate view``) makes the heightfield touchable
(:func:`palpation.live_loop.prepare_touchable`: the locally adaptive Wiener filter of
:mod:`palpation.local_wiener`, driven by ``z_std_m`` when the map has it, the spherical tip's
dilation, the band limit), then the servo process builds the surface's spline and runs.  Nobody
had timed this on a large map at the finest grid the depth pipeline writes, so, per size
(square maps at ``--spacing-um``, 60 mm x 60 mm at 2000 cells and 30 µm):

* **prepare**, without and with a per-cell ``z_std_m`` (a smooth field, about 3-30 µm, so that
  several of the filter's uncertainty levels are needed, as on a real estimate): wall time in
  total and in the denoising (up to its last progress step), and how many progress steps the bar
  shows;
* **servo start**: :meth:`palpation.realtime.ServoProcess.start` on the simulated stylus with the
  prepared surface handed in (scale reduced from 4 where the patch would not fit its workspace) -- spawning the process, the spline, the first tick: what the start
  limit (:data:`palpation.realtime.START_TIMEOUT_S`) now counts;
* the reference, in the same run: the start limit itself, and the old start (prepare + servo
  start, both inside the limit, as before the surface was prepared in the parent).

The maps are generated (``generate_skin`` seed 3, plus 10 µm rms error correlated over 1.5
cells): timing depends on the map's size and the filter's levels, not on its texture.  Writes a
Markdown report with its JSON beside it and a PNG (:func:`depth.report.write_report`).
"""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from depth.estimation.heightfield import Heightfield

__all__ = ["StepClock", "make_map", "time_prepare", "time_servo_start", "main"]


class StepClock:
    """A stand-in for a ``tqdm`` bar that notes when each progress step came (perf_counter seconds)."""

    def __init__(self) -> None:
        self.total = 0
        self.times: list[float] = []

    def update(self, n: int = 1) -> None:
        self.times.extend([time.perf_counter()] * int(n))


def make_map(cells: int, spacing_m: float, with_std: bool, seed: int = 3) -> Heightfield:
    """A ``cells`` x ``cells`` skin heightfield with correlated error (and a smooth ``z_std_m``)."""
    from scipy import ndimage

    from depth.estimation.heightfield import Heightfield
    from depth.synthetic.skin_model import generate_skin
    from palpation.noise_bench import add_noise

    skin = generate_skin((cells, cells), spacing_m, seed=seed)
    hf = add_noise(Heightfield(skin.height_m, (spacing_m, spacing_m)), "correlated", 10e-6, seed + 1)
    if not with_std:
        return hf
    field = ndimage.gaussian_filter(np.random.default_rng(seed + 2).standard_normal((cells, cells)), 30.0)
    std = np.clip(10e-6 * np.exp(field / field.std()), 3e-6, 30e-6).astype(np.float32)
    return Heightfield(hf.z, hf.spacing_m, hf.metadata, z_std_m=std)


def time_prepare(hf: Heightfield) -> tuple[dict[str, Any], np.ndarray]:
    """Wall times of :func:`~palpation.live_loop.prepare_touchable` (total, denoising) and its heights."""
    from palpation.live_loop import prepare_touchable

    clock = StepClock()
    t0 = time.perf_counter()
    heights = prepare_touchable(hf, clock)
    total = time.perf_counter() - t0
    denoise = (clock.times[-1] - t0) if clock.times else float("nan")
    return {"prepare_s": total, "denoise_s": denoise, "progress_steps": int(clock.total),
            "steps_done": len(clock.times), "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}, heights


def time_servo_start(hf: Heightfield, heights: np.ndarray) -> float:
    """Seconds :meth:`ServoProcess.start` takes on the simulated stylus with ``heights`` prepared."""
    from palpation.realtime import ServoProcess

    from palpation.scene import DEFAULT_SCALE

    scale = min(DEFAULT_SCALE, 80.0 / (max(hf.extent_m) * 1e3))  # the patch fits the stylus's 100 mm workspace
    servo = ServoProcess(hf, "sim:raster", duration_s=30.0, fifo=False, scale=scale)
    try:
        servo.prepare(heights=heights)
        t0 = time.perf_counter()
        servo.start()
        return time.perf_counter() - t0
    finally:
        servo.stop()


def _plot(rows: list[dict], limit_s: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from depth.fileio import save_figure_png

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for with_std, marker in ((False, "o"), (True, "s")):
        sel = [r for r in rows if r["z_std_m"] == with_std]
        ax.plot([r["cells"] ** 2 / 1e6 for r in sel], [r["prepare_s"] for r in sel], marker=marker,
                label=f"prepare, {'with' if with_std else 'without'} z_std_m")
    sel = [r for r in rows if not r["z_std_m"] and r.get("servo_start_s") is not None]
    ax.plot([r["cells"] ** 2 / 1e6 for r in sel], [r["servo_start_s"] for r in sel], marker="^",
            label="servo start (prepared surface)")
    ax.axhline(limit_s, color="k", linestyle="--", linewidth=1, label=f"start limit {limit_s:g} s")
    ax.set_xlabel("map cells (millions)")
    ax.set_ylabel("wall time (s)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure_png(fig, path)


def main(argv: list[str] | None = None) -> int:
    from depth.report import add_report_option, command_line, markdown_table, publish_report
    from palpation.realtime import START_TIMEOUT_S

    parser = argparse.ArgumentParser(prog="python -m palpation.bench_surface", description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000], help="map side, cells")
    parser.add_argument("--spacing-um", type=float, default=30.0, help="grid spacing, µm (default 30)")
    parser.add_argument("--no-servo", action="store_true", help="skip the servo-start measurement")
    add_report_option(parser, "surface_prepare.md")
    args = parser.parse_args(argv)
    if min(args.sizes) < 16 or not 0.1 <= args.spacing_um <= 1000.0:
        parser.error("--sizes must be at least 16 cells and --spacing-um within 0.1-1000 µm")
    from tqdm import tqdm

    spacing_m = args.spacing_um * 1e-6
    rows = []
    for cells, with_std in tqdm([(n, s) for n in args.sizes for s in (False, True)], desc="maps", unit="map"):
        hf = make_map(cells, spacing_m, with_std)
        row: dict[str, Any] = {"cells": cells, "extent_mm": cells * args.spacing_um / 1e3, "z_std_m": with_std}
        timing, heights = time_prepare(hf)
        row.update(timing)
        row["servo_start_s"] = None if (with_std or args.no_servo) else time_servo_start(hf, heights)
        rows.append(row)
    starts = [r["servo_start_s"] for r in rows if r["servo_start_s"] is not None]
    worst_start = max(starts) if starts else None
    table = markdown_table(
        ["map (cells)", "patch (mm)", "z_std_m", "prepare (s)", "of it denoising (s)", "progress steps",
         "servo start, prepared (s)", "old start: prepare + servo start (s)", "start limit (s)", "old start within it",
         "peak RSS so far (MB)"],
        [[f"{r['cells']}x{r['cells']}", r["extent_mm"], "yes" if r["z_std_m"] else "no", r["prepare_s"], r["denoise_s"],
          r["progress_steps"], r["servo_start_s"],
          r["prepare_s"] + (worst_start if worst_start is not None else 0.0), START_TIMEOUT_S,
          bool(r["prepare_s"] + (worst_start or 0.0) <= START_TIMEOUT_S), r["peak_rss_mb"]] for r in rows], digits=2)
    png = Path(args.report).with_suffix(".png")
    _plot(rows, START_TIMEOUT_S, png)
    body = "\n".join([
        f"Square generated skin maps at {args.spacing_um:g} µm (10 µm rms correlated error; with z_std_m: a smooth "
        "per-cell field of 3-30 µm), prepared by `palpation.live_loop.prepare_touchable` (default surface: local "
        "Wiener filter, 50 µm tip, 5 cycles/mm band limit) in this process, one map after the other. *Servo start, "
        "prepared*: `ServoProcess.start()` on `sim:raster` with that surface handed in (spawn, spline, first tick) - "
        "what the start limit counts now. *Old start*: prepare + the slowest servo start of this run, both of which "
        "counted against the limit before the surface was prepared in the parent (the reference; the old "
        "servo process also dropped the map's z_std_m, so its preparation was the row without it).", "",
        table, "",
        f"![prepare time against map size]({png.name})", "",
        "The old start column says whether a session on that map could start at all before this change; "
        "now the preparation runs before the limit's clock, with a progress bar on stderr (after 1 s) and "
        "interruptible by Ctrl-C / SIGTERM.",
    ])
    publish_report(args.report, "Surface preparation before a live session's first tick", body,
                   {"spacing_um": args.spacing_um, "start_limit_s": START_TIMEOUT_S, "rows": rows},
                   command=command_line("python -m palpation.bench_surface", argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
