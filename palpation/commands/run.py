"""``palpate --sim`` / ``palpate --device URI``: run the 1 kHz loop on a heightfield and report.

``palpate --sim`` with no other argument: a raster stroke of the simulated stylus over the
bundled skin heightfield on the simulated clock; writes ``trace.npz``, ``trace.csv``,
``force_trace.png`` and ``summary.json`` into ``palpation-out/`` (``--out DIR``) and prints a
short summary.  Speeds and forces of a stroke are given over the skin, in the heightfield's
frame; stiffness is in the device frame (it is checked against the device's profile).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

from palpation.params import integer_at_least, non_negative, parse_friction, positive

__all__ = ["add_arguments", "run", "build_session", "RunOptions"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the run command."""
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--sim", action="store_true", help="simulated stylus (the default)")
    src.add_argument("--device", metavar="URI", help="device URI, e.g. sim:press, serial:/dev/ttyACM0, hid:1234:5678")
    parser.add_argument("--heightfield", metavar="FILE.npz", help="heightfield to touch (default: bundled skin sample)")
    parser.add_argument("--stroke", choices=("raster", "line", "press", "press-grid"), default="raster",
                        help="scripted stroke of the simulated stylus (default raster); press-grid presses on a "
                             "grid over the patch and writes the apparent stiffness map (stiffness_map.npz/.png)")
    parser.add_argument("--tissue", default="skin", metavar="FILE.json|rigid|skin",
                        help="what lies under the surface: a tissue file (layers, inclusions), 'skin' (default: the "
                             "skin-like tissue with its documented defaults) or 'rigid' (the rigid wall, for texture studies)")
    parser.add_argument("--at", default=None, metavar="X_MM,Y_MM",
                        help="where a press is / where a line starts, skin mm from the centre of the first cell")
    parser.add_argument("--grid", type=int, default=7, help="press-grid: points per side (default 7)")
    parser.add_argument("--speed-mm-s", type=float, default=10.0, help="stroke speed over the skin, mm/s (default 10)")
    parser.add_argument("--force-n", type=float, default=1.0, help="pressing force of the hand, N (default 1)")
    parser.add_argument("--duration-s", type=float, default=None,
                        help="run length, s (sim: caps the stroke, which still lifts off; devices: default 10)")
    parser.add_argument("--lines", type=int, default=5, help="raster lines (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated hand (default 0)")
    parser.add_argument("--realtime", action="store_true", help="pace at 1 kHz on the real clock")
    parser.add_argument("--stiffness-n-per-mm", type=float, default=0.8, help="contact stiffness, N/mm (default 0.8)")
    parser.add_argument("--damping-n-s-per-m", type=float, default=0.3, help="normal damping in contact, N s/m (default 0.3)")
    parser.add_argument("--friction", default="0.35,0.25", metavar="MU_S[,MU_K]",
                        help="Coulomb friction: static[,kinetic] (default 0.35,0.25; one value: kinetic = 0.7 x static)")
    parser.add_argument("--scale", type=float, default=None, help="skin -> device magnification (default 4)")
    parser.add_argument("--height-gain", type=float, default=None, help="extra height exaggeration (default 1)")
    parser.add_argument("--tip-radius-um", type=float, default=None,
                        help="radius of the spherical tip on the skin, µm (default 50; 0: a point)")
    parser.add_argument("--bandlimit-um", type=float, default=None,
                        help="deprecated alias of --tip-radius-um (the Gaussian band-limit is gone)")
    parser.add_argument("--denoise", choices=("wiener", "spectral", "global", "white", "none"), default="wiener",
                        help="surface noise rejection (default wiener: the file's z_std_m if it has one, "
                             "else a spectral estimate of correlated error)")
    parser.add_argument("--pilot", choices=("threshold", "learned"), default=None,
                        help="first stage of the wiener denoising: threshold (hard thresholding) or learned "
                             "(a small CNN trained on generated skin; loads torch); default: the surface's default")
    parser.add_argument("--reference-heightfield", metavar="FILE.npz", default=None,
                        help="the true skin: fidelity and in-band force error are measured against it")
    parser.add_argument("--out", default="palpation-out", metavar="DIR", help="output folder (default palpation-out/)")
    parser.add_argument("--no-plot", action="store_true", help="skip force_trace.png")


@dataclass(frozen=True)
class RunOptions:
    """The run command's numeric options, checked once here (``ValueError`` naming the option)."""

    speed_mm_s: float
    force_n: float
    duration_s: float | None
    lines: int
    seed: int
    stiffness_n_per_mm: float
    damping_n_s_per_m: float
    mu_static: float
    mu_kinetic: float
    scale: float | None
    height_gain: float | None
    tip_radius_um: float
    at_mm: tuple[float, float] | None = None
    grid: int = 7

    def __post_init__(self) -> None:
        integer_at_least("--grid", self.grid, 2)
        positive("--speed-mm-s", self.speed_mm_s, "mm/s")
        positive("--force-n", self.force_n, "N")
        positive("--duration-s", self.duration_s, "s", optional=True)
        integer_at_least("--lines", self.lines, 1)
        integer_at_least("--seed", self.seed, 0)
        positive("--stiffness-n-per-mm", self.stiffness_n_per_mm, "N/mm")
        non_negative("--damping-n-s-per-m", self.damping_n_s_per_m, "N s/m")
        positive("--scale", self.scale, optional=True)
        positive("--height-gain", self.height_gain, optional=True)
        non_negative("--tip-radius-um", self.tip_radius_um, "µm")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "RunOptions":
        """The options of a parsed command line (``--friction`` parsed into its two coefficients)."""
        mu_s, mu_k = parse_friction(args.friction)
        return cls(tip_radius_um=_tip_radius_um(args), speed_mm_s=args.speed_mm_s, force_n=args.force_n, duration_s=args.duration_s, lines=args.lines,
                   seed=args.seed, stiffness_n_per_mm=args.stiffness_n_per_mm,
                   damping_n_s_per_m=args.damping_n_s_per_m, mu_static=mu_s, mu_kinetic=mu_k, scale=args.scale,
                   height_gain=args.height_gain, at_mm=parse_at(args.at), grid=getattr(args, "grid", 7))


def _tip_radius_um(args: argparse.Namespace) -> float:
    """``--tip-radius-um``, or the deprecated ``--bandlimit-um`` (a warning), or the default."""
    from palpation.surface import DEFAULT_TIP_RADIUS_M

    tip = getattr(args, "tip_radius_um", None)
    alias = getattr(args, "bandlimit_um", None)
    if alias is not None:
        non_negative("--bandlimit-um", alias, "µm")
        if tip is not None and tip != alias:
            raise ValueError(f"--bandlimit-um {alias:g} (deprecated alias) contradicts --tip-radius-um {tip:g}")
        print("palpate: warning: --bandlimit-um is deprecated; it now sets --tip-radius-um", file=sys.stderr)
        return float(alias)
    return float(DEFAULT_TIP_RADIUS_M * 1e6) if tip is None else tip


def parse_at(text: str | None) -> tuple[float, float] | None:
    """``"X_MM,Y_MM"`` -> (x, y) skin millimetres (``None`` passes)."""
    if text is None:
        return None
    try:
        values = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise ValueError(f"--at must be X_MM,Y_MM, got {text!r}") from None
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"--at must be two finite numbers X_MM,Y_MM, got {text!r}")
    return values[0], values[1]


def build_session(args: argparse.Namespace) -> dict:
    """Heightfield, scene, surface, device and parameters from the command line.

    Returns a dict with keys ``heightfield``, ``heightfield_path``, ``scene``, ``surface``,
    ``device`` (not yet opened), ``render_params``, ``duration_s``, ``warnings``, ``uri``,
    ``is_sim``.  Raises ``ValueError`` naming the option for bad values.
    """
    from depth.estimation.heightfield import load_heightfield
    from devices.base import load_profile
    from devices.registry import open_device
    from devices.sim import _parse_query
    from palpation.render import RenderParams, check_params
    from palpation.samples import sample_heightfield_path
    from palpation.scene import DEFAULT_HEIGHT_GAIN, DEFAULT_SCALE, build_surface, place_heightfield
    from palpation.simulate import stroke_device
    from palpation.surface import SurfaceParams, surface_progress, touchable_heights

    from palpation.simulate import place_tissue
    from palpation.tissue import build_tissue

    opts = RunOptions.from_args(args)
    from palpation.tissue import tissue_from_option

    tissue_params = tissue_from_option(args.tissue)
    hf_path = Path(args.heightfield) if args.heightfield else sample_heightfield_path()
    hf = load_heightfield(hf_path)
    reference_path = getattr(args, "reference_heightfield", None)
    reference = load_heightfield(reference_path) if reference_path else None
    # the touchable surface depends on the heightfield alone: prepared (minutes on a large fine map,
    # with a progress bar) before any device is opened, so that a real device's link is not left
    # unserviced meanwhile and a bad setting is refused without touching the hardware
    surface_params = SurfaceParams(tip_radius_m=opts.tip_radius_um * 1e-6, denoise=args.denoise,
                                   **({"pilot": args.pilot} if getattr(args, "pilot", None) else {}))
    with surface_progress(hf.z.shape, hf.spacing_m) as bar:
        touchable = touchable_heights(hf.z, hf.spacing_m, surface_params, hf.z_std_m, progress=bar)
    uri = args.device or f"sim:{args.stroke}"
    scheme, _, rest = uri.partition(":")
    is_sim = scheme == "sim"
    if is_sim:
        kind, query = _parse_query(rest or args.stroke)
        info = load_profile(str(query.get("profile", "sim")))
        device = None
    else:
        device = open_device(uri)
        device.open()  # real devices describe themselves in their handshake (DIY hello, HID description)
        info = device.info
    try:
        scene = place_heightfield(hf, info, scale=opts.scale or DEFAULT_SCALE,
                                  height_gain=opts.height_gain or DEFAULT_HEIGHT_GAIN)
        surface = build_surface(hf, scene, surface_params, bandlimited=touchable)
        params = RenderParams(stiffness_n_per_m=opts.stiffness_n_per_mm * 1e3, damping_n_s_per_m=opts.damping_n_s_per_m,
                              mu_static=opts.mu_static, mu_kinetic=opts.mu_kinetic)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            messages = check_params(params, info)
        duration = opts.duration_s
        if is_sim:
            # URI parameters win over the options (force_n, lines, seed; others pass through).
            force_n = float(query.pop("force_n", opts.force_n))
            lines = int(query.pop("lines", opts.lines))
            seed = int(query.pop("seed", opts.seed))
            if kind == "press-grid":
                device = None  # palpation.press_grid runs its own presses
            else:
                device = stroke_device(surface, scene, hf, kind, opts.speed_mm_s, force_n, lines, seed, duration,
                                       at_mm=opts.at_mm, tissue=tissue_params, **query)
        elif duration is None:
            duration = 10.0
        tissue = None if tissue_params is None else (
            place_tissue(tissue_params, hf, scene, str(query.get("profile", "sim"))) if is_sim else
            build_tissue(tissue_params, scene.z_scale, info, origin_m=scene.origin_m[:2], scale=scene.scale,
                         extent_m=hf.extent_m))
    except BaseException:
        if not is_sim and device is not None:  # a refused setting must not leave the port open
            device.close()
        raise
    return {
        "heightfield": hf, "heightfield_path": hf_path, "scene": scene, "surface": surface, "device": device,
        "render_params": params, "duration_s": duration if not is_sim else None, "warnings": messages,
        "uri": uri, "is_sim": is_sim, "surface_params": surface_params, "touchable": touchable, "reference": reference,
        "reference_path": reference_path, "tissue": tissue, "tissue_params": tissue_params, "options": opts,
    }


def run(args: argparse.Namespace) -> int:
    """Run the loop, save the outputs, print the summary."""
    from palpation.metrics import summarise
    from palpation.render import PassivityWarning
    from palpation.safety import event_dicts
    from palpation.servo import RealTimeClock, ServoLoop, SimulatedClock
    from palpation.trace import TraceRecorder, plot_trace, save_trace

    if args.stroke == "press-grid" and args.device and not args.device.startswith("sim:"):
        raise ValueError("--stroke press-grid runs on the simulated stylus (--sim), not on --device")
    session = build_session(args)
    for message in session["warnings"]:
        print(f"palpate: warning: {message}", file=sys.stderr)
    if args.stroke == "press-grid":
        return _run_press_grid(args, session)
    device = session["device"]
    scene = session["scene"]
    out_dir = Path(args.out)
    realtime = bool(args.realtime or not session["is_sim"])
    period = device.info.period_s
    expected = getattr(getattr(device, "schedule", None), "duration_s", session["duration_s"] or 10.0)
    recorder = TraceRecorder(capacity=int(expected / period) + 16, metadata={
        "device": device.info.name, "uri": session["uri"], "period_s": period, "scene": scene.as_dict(),
        "render_params": vars(session["render_params"]), "heightfield": str(session["heightfield_path"]),
        "surface_params": vars(session["surface_params"]), "reference_heightfield": session["reference_path"],
        "seed": args.seed, "stroke": args.stroke, "speed_mm_s": args.speed_mm_s, "force_n": args.force_n,
        "realtime": realtime, "tissue": args.tissue, "at_mm": args.at,
    })
    interrupted: KeyboardInterrupt | None = None  # Ctrl-C, or SIGTERM / SIGHUP (palpation.stop_signals)
    with device:
        with warnings.catch_warnings():  # already reported above, once
            warnings.simplefilter("ignore", PassivityWarning)
            loop = ServoLoop(device, session["surface"], session["render_params"], scene=scene, recorder=recorder,
                             tissue=session["tissue"])
        clock = RealTimeClock(period) if realtime else SimulatedClock(period)
        try:
            result = loop.run(clock, duration_s=session["duration_s"])
        except KeyboardInterrupt as exc:  # the loop has zeroed the device; `with device` closes it
            interrupted = exc
            result = None
    trace = recorder.trace()
    hf = session["heightfield"]
    summary = summarise(trace, hf, scene, reference=session["reference"],
                        reference_name=session["reference_path"],
                        tip_radius_m=session["surface_params"].tip_radius_m)
    summary.update({
        "ticks": len(trace),
        "fault": loop.fault,
        "interrupted": interrupted is not None,
        "stop_signal": None if interrupted is None else str(getattr(interrupted, "name", "SIGINT")),
        "safety_trips": loop.safety.trips,
        "watchdog_trips": loop.watchdog_trips,
        "deadline_trips": loop.deadline_trips,
        "safety_events": event_dicts(loop.safety.events),
        "scheduler": result.scheduler if result else "",
        "realtime": realtime,
        "warnings": session["warnings"],
        "outputs": ["trace.npz", "trace.csv", "summary.json"] + ([] if args.no_plot else ["force_trace.png"]),
    })
    save_trace(trace, out_dir)
    if not args.no_plot:
        plot_trace(trace, out_dir / "force_trace.png", hf.z, hf.spacing_m,
                   title=f"{device.info.name}, {args.stroke} stroke over {Path(str(session['heightfield_path'])).name}")
    from depth.fileio import atomic_write

    with atomic_write(out_dir / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2, sort_keys=True, default=str)
    _print_summary(summary, out_dir)
    if interrupted is not None:
        raise interrupted  # palpate's exit status says which signal: 130, 143, 129
    return 1 if loop.fault else 0


def _run_press_grid(args: argparse.Namespace, session: dict) -> int:
    """``--stroke press-grid``: the apparent stiffness map (stiffness_map.npz, .png, summary.json)."""
    import numpy as np

    from depth.fileio import atomic_write
    from palpation.press_grid import press_grid, save_stiffness_map

    opts = session["options"]
    params = session["tissue_params"]
    smap = press_grid(session["heightfield"], params, grid=opts.grid, force_n=opts.force_n, seed=opts.seed,
                      render_params=session["render_params"], progress=True,
                      surface_params=session["surface_params"], touchable=session["touchable"],
                      scale=session["scene"].scale, height_gain=session["scene"].height_gain)
    out_dir = Path(args.out)
    inclusions = () if params is None else params.inclusions
    outputs = ["stiffness_map.npz", "summary.json"]
    if not args.no_plot:
        outputs.insert(1, "stiffness_map.png")
    save_stiffness_map(smap, out_dir, inclusions, title=f"press-grid {opts.grid}x{opts.grid} at {opts.force_n:g} N, "
                                                        f"tissue {args.tissue}")
    if args.no_plot:
        (out_dir / "stiffness_map.png").unlink(missing_ok=True)
    summary = {"stroke": "press-grid", "grid": opts.grid, "force_n": opts.force_n, "tissue": args.tissue,
               "stiffness_n_per_mm": {"min": float(np.nanmin(smap.stiffness_n_per_mm)),
                                      "max": float(np.nanmax(smap.stiffness_n_per_mm))},
               "indentation_mm": {"min": float(np.nanmin(smap.indentation_mm)),
                                  "max": float(np.nanmax(smap.indentation_mm))},
               "faults": smap.faults, "outputs": outputs}
    with atomic_write(out_dir / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2, sort_keys=True)
    print(f"palpate: press-grid {opts.grid}x{opts.grid} at {opts.force_n:g} N ({args.tissue}): apparent stiffness "
          f"{summary['stiffness_n_per_mm']['min']:.3f}-{summary['stiffness_n_per_mm']['max']:.3f} N/mm, indentation "
          f"{summary['indentation_mm']['min']:.2f}-{summary['indentation_mm']['max']:.2f} mm; "
          f"{smap.faults} fault(s)\n  wrote {', '.join(outputs)} to {out_dir}/")
    return 1 if smap.faults else 0


def _print_summary(s: dict, out_dir: Path) -> None:
    lines = [
        f"palpate: {s['ticks']} ticks ({s['duration_s']:.2f} s), in contact {100 * s['contact_fraction']:.0f} % of the time",
        f"  force: mean {s['mean_contact_force_n']:.3f} N in contact, max {s['max_force_n']:.3f} N, "
        f"largest tick-to-tick step {s['max_force_step_n'] * 1e3:.1f} mN",
        (f"  sliding ({100 * s['sliding_fraction']:.0f} % of the time, {s['stroke_speed_mm_s']:.1f} mm/s): buzz "
         f"(> {s['hf_cutoff_hz']:g} Hz) {s['hf_force_rms_n'] * 1e3:.2f} mN rms, texture fidelity {s['texture_fidelity']:.2f} "
         f"and in-band force error {s['in_band_force_error_n'] * 1e3:.1f} mN "
         f"({s['texture_band_cyc_per_mm'][0]:g}-{s['texture_band_cyc_per_mm'][1]:g} cycles/mm) "
         f"against {s['fidelity_reference']}")
        if s["texture_fidelity"] is not None else "  sliding: none (no steady sliding in this stroke)",
        f"  passivity: contact work on the stylus {s['contact_work_j'] * 1e3:+.4f} mJ over the stroke",
    ]
    if s.get("realtime"):
        late = s["lateness_ms"]
        lines.append(f"  real time ({s['scheduler']}): lateness median {late['median']:.3f} ms, p99 {late['p99']:.3f} ms, "
                     f"max {late['max']:.2f} ms; {s['watchdog_trips']} watchdog trip(s)")
    trips = [e for e in s.get("safety_events", []) if e["kind"] in ("fault", "nan", "watchdog", "deadline")]
    if trips:
        last = trips[-1]
        lines.append(f"  safety: {len(trips)} trip(s); last {last['kind']} at {last['t_s']:.3f} s "
                     f"(|F| {last['force_before_n']:.3f} -> {last['force_after_n']:.3f} N): {last['detail']}")
    if s.get("fault"):
        lines.append(f"  FAULT: {s['fault']}")
    lines.append(f"  wrote {', '.join(s['outputs'])} to {out_dir}/")
    print("\n".join(lines))
