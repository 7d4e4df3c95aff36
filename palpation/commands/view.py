"""``palpate view``: the skin in 3D with the stylus, its proxy and the force, live or replayed.

Sources of the state shown:

* ``--device URI``: the servo loop runs in its own process on that device (``sim:raster``
  gives a scripted simulated stylus);
* no ``--device``: the **mouse stylus** (pointer for x-y, wheel or Space for pressing);
* ``--replay trace.npz``: a trace recorded by ``palpate --sim`` or ``palpate view --record``.

``--record DIR`` saves the live session's trace (``trace.npz``, ``trace.csv``, same format as
``palpate --sim``).  ``--screenshot out.png`` renders offscreen (no display needed): it runs
the session for ``--screenshot-after-s`` seconds (the mouse stylus pressing at the centre of
the view), draws, and writes the last frame.

Exit status: 0 when the window closed or ``--duration-s`` ran out, 1 when the servo loop stopped
on a fault, 130 / 143 / 129 when a SIGINT / SIGTERM / SIGHUP stopped the session -- delivered to
the command, to its whole process group or to the servo process alone (force zeroed, device
closed, the trace of ``--record`` saved in every case).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``palpate view``."""
    parser.add_argument("--heightfield", metavar="FILE.npz", help="heightfield to show (default: bundled skin sample)")
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--device", metavar="URI", help="haptic device URI, e.g. sim:raster (default: mouse stylus)")
    src.add_argument("--replay", metavar="TRACE.npz",
                     help="replay a recorded trace instead of a live session (on the heightfield it was recorded on, "
                          "when --heightfield is not given and that file is still there)")
    parser.add_argument("--lightfield", metavar="LF.npz", help="drape the centre view of this light field over the skin")
    parser.add_argument("--tissue", default="rigid", metavar="FILE.json|rigid|skin",
                        help="what the live session feels under the surface, as palpate --tissue takes it (default "
                             "rigid); a tissue file's inclusions are also drawn into the skin")
    parser.add_argument("--screenshot", metavar="OUT.png", help="render offscreen, write one frame, exit")
    parser.add_argument("--screenshot-after-s", type=float, default=1.5,
                        help="seconds of session (or replay time) before the screenshot (default 1.5)")
    parser.add_argument("--record", metavar="DIR", help="save the live session's trace (trace.npz, trace.csv) in DIR")
    parser.add_argument("--size", default="1100x800", metavar="WxH", help="window / screenshot size in pixels")
    parser.add_argument("--exaggeration", type=float, default=6.0, help="height exaggeration of the picture (default 6)")
    parser.add_argument("--stiffness-n-per-mm", type=float, default=None, help="contact stiffness, N/mm (default 0.8)")
    parser.add_argument("--friction", type=float, default=None, help="kinetic Coulomb friction (default 0.25)")
    parser.add_argument("--height-gain", type=float, default=1.0, help="haptic height exaggeration (default 1)")
    parser.add_argument("--scale", type=float, default=None, help="skin -> device magnification (default 4)")
    parser.add_argument("--speed", type=float, default=1.0, help="replay speed factor (default 1)")
    parser.add_argument("--duration-s", type=float, default=None, help="close by itself after this long")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must look like 1100x800, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ValueError(f"--size must be 16..8192 pixels a side, got {text!r}")
    return w, h


def _check(args: argparse.Namespace) -> None:
    """The options, checked once here; what runs behind (viewer, servo process) trusts them."""
    from palpation.params import non_negative, positive

    positive("--exaggeration", args.exaggeration)
    positive("--stiffness-n-per-mm", args.stiffness_n_per_mm, "N/mm", optional=True)
    non_negative("--friction", args.friction, optional=True)
    positive("--height-gain", args.height_gain)
    positive("--scale", args.scale, optional=True)
    positive("--speed", args.speed)
    positive("--duration-s", args.duration_s, "s", optional=True)
    non_negative("--screenshot-after-s", args.screenshot_after_s, "s")
    if args.record and args.replay:
        raise ValueError("--record records a live session; it cannot be combined with --replay")


def _albedo(path: str | None, hf_shape: tuple[int, int]):
    """The light field's centre view (H, W, 3) in [0, 1], draped over the whole patch.

    The depth pipeline's heightfield shares the centre view's pixel grid (row 0 = y = 0); a
    view of another aspect ratio is stretched, with a warning.
    """
    if path is None:
        return None
    from depth.lightfield.model import load_lightfield_npz

    view = load_lightfield_npz(path).centre_view
    h, w = view.shape[:2]
    if abs((w / h) / (hf_shape[1] / hf_shape[0]) - 1.0) > 0.02:
        print(f"palpate view: warning: light field view {w}x{h} and heightfield {hf_shape[1]}x{hf_shape[0]} "
              "differ in aspect ratio; the texture is stretched over the patch", file=sys.stderr)
    return view


def _heightfield_path(args: argparse.Namespace, trace) -> Path:
    """``--heightfield``, else the one a replayed trace was recorded on (if still there), else the sample."""
    from palpation.samples import sample_heightfield_path

    if args.heightfield:
        return Path(args.heightfield)
    recorded = str(trace.metadata.get("heightfield", "")) if trace is not None else ""
    if recorded and Path(recorded).is_file():
        return Path(recorded)
    return sample_heightfield_path()


def _replay_source(trace, speed: float, loop: bool):
    from palpation.trace import COLUMNS
    from palpation.viewer.sources import ReplaySource

    meta = trace.metadata
    render = meta.get("render_params", {}) if isinstance(meta.get("render_params"), dict) else {}
    scene = meta.get("scene", {}) if isinstance(meta.get("scene"), dict) else {}
    parameters = {"stiffness_n_per_m": render.get("stiffness_n_per_m", 0.0), "friction": render.get("mu_kinetic", 0.0),
                  "height_gain": scene.get("height_gain", 0.0)}
    changes = [(c["t_s"], c["name"], c["value"]) for c in meta.get("parameter_changes", [])]
    if changes:  # the metadata holds the final values; the session started from the first ones
        parameters.update(meta.get("initial_parameters", {}))
    events = meta.get("safety_events", [])
    events = [e for e in events if isinstance(e, dict)] if isinstance(events, list) else []
    return ReplaySource({c: trace[c] for c in COLUMNS}, speed=speed, loop=loop, parameters=parameters,
                        parameter_changes=changes, safety_events=events)


def run(args: argparse.Namespace) -> int:
    """Open the viewer (or write a screenshot)."""
    from depth.estimation.heightfield import load_heightfield

    _check(args)
    width, height = _size(args.size)
    trace = None
    if args.replay:
        from palpation.trace import load_trace

        trace = load_trace(args.replay)
    hf_path = _heightfield_path(args, trace)
    hf = load_heightfield(hf_path)
    albedo = _albedo(args.lightfield, hf.z.shape)
    tissue_option = getattr(args, "tissue", None) or "rigid"
    from palpation.tissue import tissue_from_option

    tissue = tissue_from_option(tissue_option)  # checked here: a bad file is refused before the servo starts
    if tissue is not None and tissue.inclusions:
        from palpation.viewer.inclusions import inclusion_albedo

        albedo = inclusion_albedo(hf.z.shape, hf.spacing_m, tissue.inclusions, albedo, tissue.thickness_mm)
    from palpation.viewer import import_pyglet

    import_pyglet(headless=True if args.screenshot else None)
    from palpation.viewer.app import PalpationViewer
    from palpation.viewer.gl_scene import DisplaySettings, SceneRenderer

    servo = None
    window = None
    try:
        if args.replay:
            source = _replay_source(trace, args.speed, loop=not args.screenshot)
            mode = f"replay {Path(args.replay).name}"
        else:
            from palpation.realtime import ServoProcess, yield_cpu_to_servo

            servo = ServoProcess(
                hf, args.device or "mouse", record_dir=args.record, heightfield_path=str(hf_path),
                stiffness_n_per_m=None if args.stiffness_n_per_mm is None else args.stiffness_n_per_mm * 1e3,
                friction=args.friction, height_gain=args.height_gain, scale=args.scale,
                tissue=tissue if tissue is not None else "rigid",  # parsed once, here
            )
            try:
                servo.start()
            except Exception:
                servo = None  # start() has stopped it and says why
                raise
            yield_cpu_to_servo()  # before the GL context: its rasteriser threads inherit it
            source = servo
            mode = "mouse stylus" if args.device is None else args.device

        def make_viewer() -> PalpationViewer:
            renderer = SceneRenderer(hf.z, hf.spacing_m, albedo=albedo,
                                     settings=DisplaySettings(exaggeration=args.exaggeration))
            return PalpationViewer(renderer, source, pointer=None if servo is None else servo.pointer,
                                   send_parameter=None if servo is None else servo.set_parameter, mode=mode)

        if args.screenshot:
            from palpation.viewer.offscreen import offscreen_window

            window = offscreen_window(width, height)
            _screenshot(make_viewer(), args, width, height)
        else:
            _interactive(make_viewer, servo, mode, args, width, height)
    finally:
        if servo is not None:
            _report(servo.stop())
            if servo.result.trace_path:
                try:
                    _session_outputs(Path(servo.result.trace_path), hf, mode)
                except (ValueError, OSError) as exc:  # the trace itself is saved; say what is missing
                    print(f"palpate view: warning: no plot/summary for the session: {exc}", file=sys.stderr)
        if window is not None:
            window.close()
    result = servo.result if servo is not None else None
    if result is not None and result.stop_signal is not None:
        # Ctrl-C reaches the whole process group, a SIGTERM may reach the servo process alone; when
        # it stops on one and the viewer closes on its end, the command still ends as stopped by
        # that signal (exit 130 SIGINT, 143 SIGTERM, 129 SIGHUP), not as a finished session
        from palpation.stop_signals import SessionSignal

        raise SessionSignal(result.stop_signal)
    return 1 if (result is not None and result.fault) else 0


def _screenshot(viewer, args: argparse.Namespace, width: int, height: int) -> None:
    from palpation.viewer.offscreen import read_pixels, save_png

    if viewer.pointer is not None:  # the mouse stylus presses at the centre of the view
        viewer.size_px = (width, height)
        viewer.press_depth_m = 60e-6
        viewer.on_pointer(width * 0.5, height * 0.5)
    t_end = time.perf_counter() + args.screenshot_after_s
    while True:
        viewer.draw(width, height)
        if time.perf_counter() >= t_end:
            break
        time.sleep(0.01)
    viewer.draw(width, height)
    out = save_png(read_pixels(width, height), args.screenshot)
    print(f"palpate view: wrote {out}")


def _interactive(make_viewer, servo, mode: str, args: argparse.Namespace, width: int, height: int) -> None:
    from palpation.viewer.app import run_window

    t_end = None if args.duration_s is None else time.perf_counter() + args.duration_s

    def should_stop() -> bool:
        if t_end is not None and time.perf_counter() >= t_end:
            return True
        return servo is not None and not servo.is_alive()

    run_window(make_viewer, width, height, title=f"palpate view - {mode}", should_stop=should_stop)


def _session_outputs(trace_path: Path, hf, mode: str) -> None:
    """Beside a recorded trace, what ``palpate --sim`` writes too: ``force_trace.png`` and ``summary.json``."""
    import json

    from depth.fileio import atomic_write
    from palpation.metrics import summarise
    from palpation.scene import Scene
    from palpation.trace import load_trace, plot_trace

    trace = load_trace(trace_path)
    if len(trace) < 2:
        return
    out_dir = trace_path.parent
    scene = Scene(**trace.metadata.get("scene", {}))
    summary = summarise(trace, hf, scene)
    summary.update({"ticks": len(trace), "source": "palpate view", "device": mode,
                    "parameter_changes": trace.metadata.get("parameter_changes", []),
                    "safety_events": trace.metadata.get("safety_events", [])})
    with atomic_write(out_dir / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2, sort_keys=True, default=str)
    plot_trace(trace, out_dir / "force_trace.png", hf.z, hf.spacing_m, title=f"palpate view session ({mode})")
    print(f"palpate view: wrote summary.json and force_trace.png to {out_dir}/")


def _report(result) -> None:
    if result.stop_reason == "not started" and not result.fault:
        print("palpate view: no servo loop ran (stopped while the surface was prepared); no force was commanded")
    elif not result.fault:
        print(f"palpate view: servo loop stopped ({result.stop_reason or 'no reason given'}) after "
              f"{result.ticks} ticks; force zeroed")
    if result.trace_path:
        print(f"palpate view: session trace saved to {result.trace_path}")
    for message in result.messages:
        if message.startswith("Traceback"):
            continue
        print(f"palpate view: {message}", file=sys.stderr)
    if result.fault:
        print(f"palpate view: servo loop stopped on a fault: {result.fault} (force zeroed)", file=sys.stderr)
