"""The ``palpate`` command.

``palpate --sim`` / ``palpate --device URI`` run the servo loop (module
``palpation.commands.run``); ``palpate <command> ...`` runs one of :data:`COMMANDS`.
Errors that come from the user's input (bad files, bad values, a missing device) are printed
as one line, ``palpate: error: ...``, with exit status 2; ``--debug`` shows the traceback.
Exit status: 0 done, 1 the servo loop stopped on a fault, 2 a user error, ``128 + N`` stopped by
signal N -- 130 Ctrl-C (SIGINT), 143 SIGTERM, 129 SIGHUP -- after the force was zeroed, the
device closed and the trace so far saved (:mod:`palpation.stop_signals`).
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
from typing import Sequence

#: command name -> (module under palpation.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "depth": ("depth", "light field -> disparity -> skin heightfield .npz (+ PNG preview, mesh)"),
    "normalise": ("normalise", "illumination-normalise one image (8/16-bit PNG/TIFF; default: CGAN + reflectance fusion)"),
    "calibrate": ("calibrate", "field-curvature calibration (Eq. 4) from a checkerboard light field"),
    "view": ("view", "the skin in 3D with stylus, proxy and force: live (device or mouse stylus) or a replayed trace"),
    "devices": ("devices", "list connected haptic devices (serial ports, HID) and how to open them"),
    "train-cgan": ("train_cgan", "train the pix2pix illumination generator (synthetic or real pairs)"),
    "eval-illumination": ("eval_illumination", "the paper's Table 1: SSIM/PSNR/MSE of every illumination method"),
    "bench-depth": ("bench_depth", "benchmark the depth pipeline on generated skin light fields"),
    "bench-servo": ("bench_servo", "benchmark the servo tick (compute time) and real-time pacing"),
    "bench-noise": ("bench_noise", "force quality on noisy copies of a clean surface: fidelity and buzz vs noise level"),
    "bench-devices": ("bench_devices", "benchmark each device protocol's round trip over its emulator"),
}

RUN_MODULE = "run"
#: The exit statuses, as the help says them.
EXIT_STATUS_HELP = ("exit status: 0 done; 1 the servo loop stopped on a fault; 2 bad input; 130 Ctrl-C (SIGINT), "
                    "143 SIGTERM, 129 SIGHUP: the session was stopped by that signal, force zeroed, device closed, "
                    "trace so far saved")


def _load(module: str):
    return importlib.import_module(f"palpation.commands.{module}")


def _user_errors() -> tuple[type[BaseException], ...]:
    from devices.base import DeviceError

    return (ValueError, OSError, KeyError, DeviceError)


def build_parser(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, str]:
    """The parser for this command line and the module that runs it."""
    if argv and argv[0] in COMMANDS:
        module, help_text = COMMANDS[argv[0]]
        parser = argparse.ArgumentParser(prog=f"palpate {argv[0]}", description=help_text, epilog=EXIT_STATUS_HELP)
    else:
        module = RUN_MODULE
        width = max(map(len, COMMANDS)) + 1
        listing = "\n".join(f"  {name:<{width}} {text}" for name, (_, text) in COMMANDS.items())
        parser = argparse.ArgumentParser(
            prog="palpate",
            description="Touch skin measured by a light-field camera: run the 1 kHz haptic loop "
                        "(--sim or --device URI), or one of the commands below.",
            epilog=f"commands (palpate COMMAND --help):\n{listing}\n\n{EXIT_STATUS_HELP}",
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    _load(module).add_arguments(parser)
    return parser, module


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``palpate``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser, module = build_parser(argv)
    args = parser.parse_args(argv[1:] if module != RUN_MODULE else argv)
    args.command_line = " ".join(["palpate", *map(shlex.quote, argv)])  # what a report says wrote it
    from palpation.stop_signals import exit_status, signals_end_session

    with signals_end_session():  # SIGTERM / SIGHUP take Ctrl-C's path: force zeroed, device closed
        try:
            return int(_load(module).run(args) or 0)
        except KeyboardInterrupt as exc:
            status = exit_status(exc)
            print("palpate: interrupted" if status == 130 else f"palpate: terminated by {exc}", file=sys.stderr)
            return status
        except _user_errors() as exc:
            if args.debug:
                raise
            message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            print(f"palpate: error: {message}", file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())
