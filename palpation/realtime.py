"""The servo loop in its own process, its state in shared memory, parameters through a queue.

Why a process: the 1 kHz loop must not share a GIL with rendering, window events or file
I/O; a thread would stall for every frame the viewer draws.  :class:`ServoProcess` (the
parent's handle) starts :func:`_servo_main` with the ``spawn`` start method (a clean
interpreter: no inherited GL context, locks or threads) and talks to it through:

* the **heightfield** in a :class:`~palpation.shared_state.SharedArray` (copied once, not
  pickled through a pipe);
* the **live state** (device point, proxy, force, contact, loop statistics, parameters in
  force, status) in a seqlocked :data:`~palpation.shared_state.LIVE_STATE` record, written
  every tick, read by the viewer at display rate without locks;
* the **pointer** record of the mouse stylus (:mod:`palpation.mouse_stylus`), when the device
  is ``mouse``;
* a **parameter queue** (``stiffness_n_per_m``, ``friction``, ``height_gain``): the loop
  checks it between ticks and applies changes there, never in the middle of a tick;
* a **stop event** and a **result queue** (final statistics, fault message, trace path).

Shutdown from any side zeroes the force (each path has a test in
``tests/palpation/test_realtime.py``):

* the viewer closes or the caller calls :meth:`ServoProcess.stop` -> stop event;
* Ctrl-C: SIGINT reaches the whole foreground process group; the child's handler turns it
  into a stop request, the parent's ``KeyboardInterrupt`` calls :meth:`stop`; SIGTERM and
  SIGHUP likewise (the parent's through :mod:`palpation.stop_signals`), and a signal that
  reached the child alone still ends the command with ``128 +`` its number
  (:attr:`ServoResult.stop_signal`);
* the parent dies (viewer crash): the child notices within ``PARENT_CHECK_TICKS`` ticks;
* a device error or any exception in the loop: caught in the child, force zeroed, status
  ``FAULTED`` with the message, which :meth:`ServoProcess.stop` returns (and the viewer shows).

In every case the child's ``finally`` commands zero force and closes the device before it
reports.  A ``SIGKILL`` of the servo process (or any death by a signal, a crash of the
interpreter) skips that ``finally``: then the parent, as soon as it notices (its next
:meth:`ServoProcess.read_state` -- the viewer calls it every frame --, :meth:`~ServoProcess.is_alive`
or :meth:`~ServoProcess.stop`), **reopens the device and commands zero**
(:meth:`ServoProcess.zero_after_crash`), and marks the live state FAULTED.  Between the kill
and that moment (one viewer frame) the firmware's keep-alive is the only guard -- DIY and HID
firmware drop the force after 100 ms; an Inverse3 is not known to.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np

from depth.estimation.heightfield import Heightfield
from palpation.params import non_negative
from palpation.shared_state import (LIVE_STATE, POINTER_STATE, STATUS_FAULTED, STATUS_RUNNING, STATUS_STARTING,
                                    STATUS_STOPPED, SeqlockRecord, SharedArray)

if TYPE_CHECKING:
    from palpation.tissue import TissueParams

__all__ = ["ServoProcess", "ServoStartError", "yield_cpu_to_servo", "VIEWER_NICE", "ServoSpec", "ServoResult", "LoopStats", "PARAMETERS", "ON_TIME_BOUND_S",
           "lateness_summary"]

#: Parameters the viewer may change while the loop runs.
PARAMETERS = ("stiffness_n_per_m", "friction", "height_gain")
#: A tick is on time when it starts at most this late against its schedule: half a 1 kHz
#: period, so the force it writes still belongs to its own period.
ON_TIME_BOUND_S = 0.5e-3
#: How often (ticks) the loop looks for a dead parent and refreshes the HUD statistics.
PARENT_CHECK_TICKS = 50
#: Parameter changes from the viewer are looked for every this many ticks (10 ms at 1 kHz).
PARAMS_CHECK_TICKS = 10
STATS_TICKS = 100
#: Start limit, seconds: from spawning the servo process to its first tick (interpreter, imports,
#: the spline of the prepared surface, opening the device).  The touchable surface is prepared
#: before it counts (:meth:`ServoProcess.prepare`: minutes on a 2000 x 2000 map at 30 µm,
#: ``assets/docs/reports/surface_prepare.md``).
START_TIMEOUT_S = 20.0
#: The start limit's clock (a name of its own, so that a test can move time without sleeping).
_now = time.monotonic


class ServoStartError(OSError):
    """The servo process could not start its loop (device, placement, ...); the message says why."""


@dataclass(frozen=True)
class ServoSpec:
    """Everything the servo process needs (picklable; shared memory is passed by name).

    ``device_uri``: ``"mouse"`` for the mouse stylus, else a :func:`devices.registry.open_device`
    URI; ``device_factory``: optional ``"module:function"`` called as ``f(device_uri)`` instead
    (tests use it to inject faults); ``heightfield_path``: the heightfield's file, recorded in
    the trace's metadata; ``fifo``: ask for ``SCHED_FIFO`` (granted only with the privilege);
    ``record_dir``: where the session trace is saved on exit
    (``None``: not recorded); ``duration_s``: stop by itself after this long (``None``: run
    until stopped); ``keep_lateness_ticks``: how many per-tick lateness values to return;
    ``tissue``: what lies under the surface, as ``palpate --tissue`` takes it (``rigid``,
    ``skin`` or a tissue file; :func:`palpation.tissue.tissue_from_option`), or the
    :class:`~palpation.tissue.TissueParams` the caller already parsed from it (so a file is
    read once, by the process that checked it); ``touchable``: the touchable heights
    (:func:`palpation.live_loop.prepare_touchable`) in shared memory, prepared by the parent
    before the start limit counts (``None``: the servo process prepares them itself).
    """

    device_uri: str
    heightfield: tuple[str, tuple[int, ...], str]
    spacing_m: tuple[float, float]
    live_name: str
    pointer_name: str | None = None
    stiffness_n_per_m: float | None = None
    friction: float | None = None
    height_gain: float = 1.0
    scale: float | None = None
    rate_hz: float = 1000.0
    record_dir: str | None = None
    duration_s: float | None = None
    keep_lateness_ticks: int = 0
    device_factory: str | None = None
    heightfield_path: str | None = None
    fifo: bool = True
    tissue: str | TissueParams = "rigid"
    touchable: tuple[str, tuple[int, ...], str] | None = None


@dataclass
class ServoResult:
    """What the servo process reports when it ends."""

    ticks: int = 0
    wall_s: float = 0.0
    fault: str | None = None
    stop_reason: str = ""
    trace_path: str | None = None
    last_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lateness_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    messages: list[str] = field(default_factory=list)

    @property
    def stop_signal(self) -> int | None:
        """The signal (SIGINT, SIGTERM, SIGHUP) that stopped the servo process without a fault, else ``None``."""
        from palpation.stop_signals import signal_number

        return signal_number(self.stop_reason) if self.fault is None else None

    @property
    def interrupted(self) -> bool:
        """Stopped by a SIGINT (Ctrl-C) that reached the servo process, without a fault."""
        return self.stop_signal == signal.SIGINT


def lateness_summary(lateness_s: np.ndarray, bound_s: float = ON_TIME_BOUND_S) -> dict[str, float]:
    """On-time fraction and lateness percentiles (seconds) of per-tick lateness values."""
    lat = np.asarray(lateness_s, dtype=np.float64)
    if lat.size == 0:
        return {"ticks": 0, "on_time_fraction": float("nan"), "p50_s": float("nan"), "p90_s": float("nan"),
                "p99_s": float("nan"), "p999_s": float("nan"), "max_s": float("nan")}
    p50, p90, p99, p999 = np.percentile(lat, [50, 90, 99, 99.9])
    return {"ticks": int(lat.size), "on_time_fraction": float(np.mean(lat <= bound_s)), "p50_s": float(p50),
            "p90_s": float(p90), "p99_s": float(p99), "p999_s": float(p999), "max_s": float(lat.max())}


class LoopStats:
    """Rolling loop statistics over the last second for the HUD (ring buffers, no allocation per tick)."""

    def __init__(self, rate_hz: float, keep_ticks: int = 0) -> None:
        n = max(int(round(rate_hz)), 10)
        self._lat = np.zeros(n)
        self._t = np.full(n, -np.inf)
        self._k = 0
        self.keep = np.zeros(int(keep_ticks))
        self.kept = 0

    def add(self, t_s: float, lateness_s: float) -> None:
        """One tick's actual time and lateness, seconds."""
        i = self._k % self._lat.size
        self._lat[i] = lateness_s
        self._t[i] = t_s
        self._k += 1
        if self.kept < self.keep.size:
            self.keep[self.kept] = lateness_s
            self.kept += 1

    def summary(self, now_s: float) -> dict[str, float]:
        """rate_hz, on_time_fraction, lateness_p99_s, lateness_max_s over the last second."""
        recent = self._t > now_s - 1.0
        if not recent.any():
            return {"rate_hz": 0.0, "on_time_fraction": 0.0, "lateness_p99_s": 0.0, "lateness_max_s": 0.0}
        lat = self._lat[recent]
        span = min(1.0, now_s - float(self._t[recent].min()))
        return {"rate_hz": float(recent.sum() / span) if span > 0 else 0.0,
                "on_time_fraction": float(np.mean(lat <= ON_TIME_BOUND_S)),
                "lateness_p99_s": float(np.percentile(lat, 99)), "lateness_max_s": float(lat.max())}


#: Nice increment the viewer takes once the servo process runs (see :func:`yield_cpu_to_servo`).
VIEWER_NICE = 10


def yield_cpu_to_servo(increment: int = VIEWER_NICE) -> str:
    """Lower this thread's CPU priority so that the servo process wins when both want a core.

    Call it in the viewer after :meth:`ServoProcess.start` (the servo process must not inherit
    it) and before the OpenGL context is made (a software rasteriser's worker threads inherit
    it from the thread that creates them; on Linux the nice value is per thread).  Without the
    privilege for ``SCHED_FIFO`` this is what keeps the loop punctual while a frame renders;
    with it, it costs nothing.  Returns what was done.
    """
    if not hasattr(os, "nice"):
        return "priority unchanged (no os.nice here)"
    try:
        return f"viewer nice {os.nice(int(increment))}"
    except OSError as exc:
        return f"priority unchanged ({exc})"


@contextlib.contextmanager
def _main_module_hidden() -> Iterator[None]:
    """Keep ``spawn`` from re-running the parent's ``__main__`` in the child.

    By default a spawned child imports the parent's main script or module (``palpate``'s
    entry point, a user's script without an ``if __name__ == "__main__"`` guard) before it
    runs its target -- which would start a second viewer.  The servo process needs nothing
    from ``__main__`` (its target is :func:`_servo_main`, pickled by reference), so the main
    module's ``__spec__`` and ``__file__`` are hidden while the child is started.
    """
    main = sys.modules.get("__main__")
    saved = {name: main.__dict__[name] for name in ("__spec__", "__file__") if main is not None and name in main.__dict__}
    try:
        if main is not None:
            main.__dict__.pop("__file__", None)
            main.__dict__["__spec__"] = None
        yield
    finally:
        if main is not None:
            main.__dict__.pop("__spec__", None)
            main.__dict__.update(saved)


# ------------------------------------------------------------------------------------------
# parent side
# ------------------------------------------------------------------------------------------
class ServoProcess:
    """Handle on a servo loop running in its own process (see the module docstring).

    Parameters
    ----------
    heightfield : the skin to touch.
    device_uri : ``"mouse"`` (mouse stylus; the viewer writes :attr:`pointer_name`) or a device URI.
    record_dir : save the session trace (``trace.npz``, ``trace.csv``) there on exit.
    Other keywords go to :class:`ServoSpec`.

    Use as a context manager, or call :meth:`start` and :meth:`stop`.
    """

    def __init__(self, heightfield: Heightfield, device_uri: str = "mouse", *,
                 record_dir: str | Path | None = None, **spec_options: Any) -> None:
        self._ctx = mp.get_context("spawn")
        self._heightfield = heightfield
        self._hf = SharedArray.create(np.asarray(heightfield.z, dtype=np.float32))
        self._touchable: SharedArray | None = None
        self.prepare_s: float | None = None
        self._live = SeqlockRecord(LIVE_STATE)
        self._pointer = SeqlockRecord(POINTER_STATE) if device_uri == "mouse" else None
        self.spec = ServoSpec(
            device_uri=device_uri, heightfield=self._hf.spec(),
            spacing_m=tuple(float(s) for s in heightfield.spacing_m), live_name=self._live.name,
            pointer_name=None if self._pointer is None else self._pointer.name,
            record_dir=None if record_dir is None else str(record_dir), **spec_options,
        )
        self._stop = self._ctx.Event()
        self._params: Any = self._ctx.Queue()
        self._results: Any = self._ctx.Queue()
        self._process: Any = None
        self.result: ServoResult | None = None
        self.crash_note: str | None = None

    @property
    def pointer(self) -> SeqlockRecord | None:
        """The mouse stylus's pointer record (write side), or ``None`` for a real device."""
        return self._pointer

    @property
    def pid(self) -> int | None:
        """Process id of the servo process once started."""
        return None if self._process is None else self._process.pid

    def prepare(self, progress: bool = True, heights: np.ndarray | None = None) -> float:
        """Prepare the touchable surface here, before the servo process starts (idempotent).

        Denoising a large fine map takes seconds to minutes (``reports/surface_prepare.md``);
        done here, it shows a progress bar (``progress``; after a second) and a Ctrl-C or
        SIGTERM stops it, and the start limit only counts what the servo process itself does.
        ``heights``: :func:`palpation.live_loop.prepare_touchable` of this heightfield when the
        caller has it already (a benchmark).  Returns the seconds it took (also :attr:`prepare_s`).
        """
        if self._touchable is None:
            from palpation.live_loop import prepare_touchable
            from palpation.surface import surface_progress

            hf = self._heightfield
            t0 = time.perf_counter()
            bar = surface_progress(hf.z.shape, hf.spacing_m) if progress and heights is None else None
            try:
                heights = prepare_touchable(hf, bar) if heights is None else np.asarray(heights, dtype=np.float64)
            finally:
                if bar is not None:
                    bar.close()
            self._touchable = SharedArray.create(heights)
            self.spec = replace(self.spec, touchable=self._touchable.spec())
            self.prepare_s = time.perf_counter() - t0
        return float(self.prepare_s or 0.0)

    def start(self, timeout_s: float | None = None) -> "ServoProcess":
        """Prepare the surface (:meth:`prepare`), start the process and wait until its first tick
        ran (or it failed to start), at most ``timeout_s`` (default :data:`START_TIMEOUT_S`)
        after the process was spawned.

        Raises :class:`ServoStartError` (with the child's message) when the loop faulted
        before running, e.g. the device could not be opened, or did not start in time (the
        message names the map and what the time went on); a SIGINT / SIGTERM that stopped
        the servo process before its first tick raises :class:`~palpation.stop_signals.SessionSignal`.
        """
        timeout_s = START_TIMEOUT_S if timeout_s is None else float(timeout_s)
        try:
            self.prepare()
        except BaseException:  # a bad map, bad pilot weights, a Ctrl-C: no process ran; free the shared memory
            self.stop()
            raise
        self._process = self._ctx.Process(target=_servo_main, name="palpate-servo",
                                          args=(self.spec, self._stop, self._params, self._results), daemon=True)
        with _main_module_hidden():
            self._process.start()
        deadline = _now() + timeout_s
        while _now() < deadline:
            state = self._live.read()
            if state["status"] == STATUS_RUNNING and state["tick"] > 0:
                return self
            if state["status"] in (STATUS_FAULTED, STATUS_STOPPED) or not self._process.is_alive():
                result = self.stop()
                if result.stop_signal is not None:  # stopped by a signal while starting: not a start error
                    from palpation.stop_signals import SessionSignal

                    raise SessionSignal(result.stop_signal)
                raise ServoStartError(f"servo loop did not start: {result.fault or result.stop_reason}")
            time.sleep(0.005)
        shape = self._heightfield.z.shape
        self.stop()
        raise ServoStartError(
            f"servo loop did not start within {timeout_s:g} s (heightfield {shape[0]}x{shape[1]} cells; its touchable "
            f"surface was prepared before, in {self.prepare_s or 0.0:.1f} s; the time went on starting the servo "
            f"process, the surface's spline and opening {self.spec.device_uri})")

    def read_state(self) -> dict[str, Any]:
        """The newest live state (see :data:`LIVE_STATE`); a servo process found dead by a
        signal is handled first (:meth:`zero_after_crash`)."""
        self._check_crash()
        return self._live.read()

    def _check_crash(self) -> None:
        process = self._process
        if self.crash_note is not None or process is None or process.is_alive():
            return
        code = process.exitcode
        if code is not None and code != 0:  # killed by a signal or crashed: its finally did not run
            self.zero_after_crash(code)

    def zero_after_crash(self, exit_code: int | None = None) -> str:
        """Reopen the device the dead servo process held and command zero force (then close it).

        The mouse stylus and the simulated stylus exert no force: nothing to do.  Returns (and
        keeps in :attr:`crash_note`) what was done.
        """
        uri = self.spec.device_uri
        what = f"servo process ended by exit code {exit_code}"
        if uri == "mouse" or (uri.startswith("sim:") and not self.spec.device_factory):
            note = f"{what}; {uri} exerts no force"
        else:
            try:
                device = _open_device(self.spec, None)  # the same device the child opened
                device.open()
                try:
                    device.zero()
                finally:
                    device.close()
                note = f"{what}; the parent reopened {uri} and commanded zero force"
            except Exception as exc:  # noqa: BLE001 - report, never raise from here
                note = f"{what}; reopening {uri} to command zero failed: {type(exc).__name__}: {exc}"
        self.crash_note = note
        try:
            self._live.write({"force_n": np.zeros(3), "engaged": 0.0, "status": STATUS_FAULTED})
        except Exception:  # noqa: BLE001 - the record may already be released
            pass
        return note

    # the viewer's StateSource protocol
    read = read_state

    def set_parameter(self, name: str, value: float) -> None:
        """Queue a parameter change; the loop applies it between two ticks."""
        if name not in PARAMETERS:
            raise ValueError(f"unknown servo parameter {name!r}; known: {', '.join(PARAMETERS)}")
        self._params.put((name, non_negative(f"servo parameter {name}", float(value))))

    def is_alive(self) -> bool:
        """Whether the servo process is still running (a dead one is handled: :meth:`zero_after_crash`)."""
        alive = self._process is not None and self._process.is_alive()
        if not alive:
            self._check_crash()
        return alive

    def stop(self, timeout_s: float = 5.0) -> ServoResult:
        """Ask the loop to stop (force zeroed by the child), wait for it, free the shared memory.

        Idempotent; returns the child's :class:`ServoResult`.  A child that does not end in
        ``timeout_s`` is terminated (SIGTERM, also handled as a stop), then killed.
        """
        if self.result is not None:
            return self.result
        self._stop.set()
        result = None
        if self._process is not None:
            deadline = time.monotonic() + timeout_s
            while result is None and time.monotonic() < deadline:
                try:
                    result = self._results.get(timeout=0.05)
                except queue.Empty:
                    if not self._process.is_alive():
                        try:
                            result = self._results.get(timeout=0.5)
                        except queue.Empty:
                            break
            self._process.join(timeout=max(deadline - time.monotonic(), 0.5))
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(timeout=2.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(timeout=2.0)
        if result is None and self._process is None:  # stopped before it started (e.g. Ctrl-C while preparing)
            result = ServoResult(stop_reason="not started")
        if result is None:
            code = None if self._process is None else self._process.exitcode
            self._check_crash()
            result = ServoResult(fault=f"servo process ended without a report (exit code {code})")
            if self.crash_note:
                result.messages.append(self.crash_note)
        self.result = result
        self._release()
        return result

    def _release(self) -> None:
        for rec in (self._live, self._pointer, self._hf, self._touchable):
            if rec is not None:
                rec.unlink()
        for q in (self._params, self._results):
            q.close()
            q.join_thread()

    def close(self) -> None:
        """Same as :meth:`stop` (the viewer's StateSource protocol)."""
        self.stop()

    def __enter__(self) -> "ServoProcess":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


# ------------------------------------------------------------------------------------------
# child side
# ------------------------------------------------------------------------------------------
class _StopRequest:
    """Set by SIGINT / SIGTERM / SIGHUP in the servo process: stop after the current tick."""

    def __init__(self) -> None:
        self.reason = ""

    def __call__(self, signum: int, frame: Any) -> None:
        self.reason = signal.Signals(signum).name


def _open_device(spec: ServoSpec, loop: Any):
    """The device ``spec`` names; the skin is placed in its workspace on ``loop``."""
    if spec.device_factory:
        import importlib

        module, func = spec.device_factory.split(":")
        return getattr(importlib.import_module(module), func)(spec.device_uri)
    if spec.device_uri == "mouse":
        from palpation.mouse_stylus import MouseStylus

        return MouseStylus(spec.pointer_name, loop.to_device)
    scheme, _, rest = spec.device_uri.partition(":")
    if scheme == "sim":
        return _sim_device(rest, loop, spec.duration_s)
    from devices.registry import open_device

    return open_device(spec.device_uri)


def _sim_device(rest: str, loop: Any, duration_s: float | None):
    """The simulated stylus scripted over this skin exactly as ``palpate --sim`` scripts it.

    ``rest`` is the URI after ``sim:`` (``raster``, ``press?force_n=0.5``, ...); a stroke
    lasts ``duration_s`` when given.
    """
    from devices.base import load_profile
    from devices.sim import _parse_query
    from palpation.simulate import stroke_device

    stroke, options = _parse_query(rest or "raster")
    loop.place(load_profile(str(options.pop("profile", "sim"))))
    return stroke_device(loop.surface, loop.scene, loop.heightfield, stroke or "raster",
                         duration_s=duration_s, tissue=loop.tissue_params, **options)


def _servo_main(spec: ServoSpec, stop_event: Any, params: Any, results: Any) -> None:
    """Entry point of the servo process."""
    from palpation.stop_signals import STOP_SIGNALS

    stop_request = _StopRequest()
    for signum in (signal.SIGINT, *STOP_SIGNALS):
        if signal.getsignal(signum) != signal.SIG_IGN:  # nohup's SIGHUP stays ignored
            signal.signal(signum, stop_request)
    result = ServoResult()
    live = SeqlockRecord(LIVE_STATE, name=spec.live_name)
    hf_shared = SharedArray.attach(*spec.heightfield)
    touchable = None if spec.touchable is None else SharedArray.attach(*spec.touchable)
    device = None
    loop = None
    t_start = time.perf_counter()
    try:
        live.write({"status": STATUS_STARTING})
        hf = Heightfield(np.array(hf_shared.array), spec.spacing_m, {"source": "shared memory"})
        from palpation.live_loop import LiveLoop

        loop = LiveLoop(hf, spec, touchable=None if touchable is None else np.array(touchable.array))
        device = _open_device(spec, loop)
        device.open()
        loop.attach(device)
        _run(loop, spec, live, stop_event, params, stop_request, result)
    except BaseException as exc:  # every fault ends here: device errors, loop faults, bugs
        from devices.base import DeviceError

        if isinstance(exc, DeviceError):
            kind = "device error"
        elif isinstance(exc, ValueError) and result.ticks == 0 and not result.stop_reason:
            kind = "invalid setting"  # refused before the first tick (placement, parameters)
        else:
            kind = "loop fault"
        # DeviceError is the loop's own report, an invalid setting a message for the user
        name = "" if type(exc) is DeviceError or kind == "invalid setting" else f"{type(exc).__name__}: "
        result.fault = f"{kind}: {name}{exc}"
        result.messages.append(traceback.format_exc())
    finally:
        if device is not None:
            for action in (device.zero, device.close):
                try:
                    action()
                except Exception as exc:  # the device may be gone; never mask the shutdown
                    result.messages.append(f"{action.__name__} failed: {exc}")
        result.last_force_n = (0.0, 0.0, 0.0)
        result.wall_s = time.perf_counter() - t_start
        if loop is not None:
            result.messages.extend(loop.messages)
            if spec.record_dir is not None:
                try:
                    result.trace_path = str(loop.save_trace(spec.record_dir))
                except Exception as exc:
                    result.messages.append(f"saving the trace failed: {exc}")
        live.write({"force_n": np.zeros(3), "contact": 0.0, "engaged": 0.0,
                    "status": STATUS_FAULTED if result.fault else STATUS_STOPPED})
        results.put(result)
        live.close()
        hf_shared.close()
        if touchable is not None:
            touchable.close()


def _run(loop: Any, spec: ServoSpec, live: SeqlockRecord, stop_event: Any, params: Any,
         stop_request: _StopRequest, result: ServoResult) -> None:
    """The paced loop: wait for the tick's time, run it, publish, apply parameter changes.

    Pacing, gc and scheduling are the servo loop's own (:class:`~palpation.servo.RealTimeClock`,
    :func:`~palpation.servo.realtime_context`); this adds the stop checks, the live state
    and the parameter queue around :meth:`~palpation.servo.ServoLoop.step`.
    """
    from palpation.safety import event_fields
    from palpation.servo import realtime_context

    stats = LoopStats(spec.rate_hz, spec.keep_lateness_ticks)
    parent = mp.parent_process()
    live.write({"status": STATUS_RUNNING, **loop.parameters()})
    k = 0
    n_events = 0
    with realtime_context(fifo=spec.fifo) as rt_info, loop.deadline_running():
        result.messages.append(f"scheduler: {rt_info['scheduler']}")
        clock = loop.clock()
        t_wall0 = time.perf_counter()
        while True:
            if stop_request.reason:
                result.stop_reason = stop_request.reason
                break
            if k % PARENT_CHECK_TICKS == 0:
                if stop_event.is_set():
                    result.stop_reason = "stop requested"
                    break
                if parent is not None and not parent.is_alive():
                    result.stop_reason = "parent process died"
                    break
            t_s, lateness = clock.wait()
            if spec.duration_s is not None and t_s >= spec.duration_s:
                result.stop_reason = "duration reached"
                break
            device_m, proxy_m, force_n, contact, engaged = loop.tick(t_s, lateness)
            k += 1
            result.ticks = k
            now = time.perf_counter() - t_wall0
            stats.add(now, lateness)
            record = {"tick": float(k), "t_s": t_s, "device_m": device_m, "proxy_m": proxy_m,
                      "force_n": force_n, "contact": contact, "engaged": engaged}
            if k % STATS_TICKS == 0:
                record.update(stats.summary(now))
            if len(loop.events) != n_events:  # a safety event happened: publish it for the HUD
                n_events = len(loop.events)
                record.update(event_fields(loop.events))
            live.write(record)
            loop.between_ticks()
            if k % PARAMS_CHECK_TICKS == 0 and not params.empty():  # a pipe poll: not every tick
                _apply_parameters(loop, params, live, result)
            if loop.finished:
                result.stop_reason = "stroke finished"
                break
    result.lateness_s = stats.keep[:stats.kept].copy()


def _apply_parameters(loop: Any, params: Any, live: SeqlockRecord, result: ServoResult) -> None:
    """Drain the queue and apply each change (between ticks); refused values are reported."""
    while True:
        try:
            name, value = params.get_nowait()
        except queue.Empty:
            break
        try:
            loop.set_parameter(name, value)
        except ValueError as exc:
            result.messages.append(f"parameter {name}={value:g} refused: {exc}")
    live.write(loop.parameters())
