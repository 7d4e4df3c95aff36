"""The 1 kHz servo loop: read device -> contact force -> safety envelope -> write force -> record.

Structure
---------
:class:`ServoLoop` owns one device, one surface, the contact parameters, the safety envelope
and an optional :class:`~palpation.trace.TraceRecorder`.  :meth:`ServoLoop.step` runs one tick
and can be called from any outer loop (another process's, a GUI's); :meth:`ServoLoop.run`
is the stand-alone loop driven by a clock.  Parameter changes (:meth:`ServoLoop.update_params`)
are queued and applied at the start of the next tick, never in the middle of one.

Clocks
------
:class:`SimulatedClock` ticks as fast as the computation allows and reports zero lateness:
a simulated run is deterministic, bit for bit.  :class:`RealTimeClock` paces ticks on
``time.perf_counter`` with a hybrid wait (``time.sleep`` until ``spin_s`` before the deadline,
then a busy spin), records each tick's lateness, and never bursts to catch up: after a stall
longer than a period the schedule restarts from now.  While a real-time run lasts,
:func:`realtime_context` disables the garbage collector, shortens the interpreter's thread
switch interval (the default 5 ms stalls a 1 kHz loop sharing a process with busy threads)
and asks for ``SCHED_FIFO`` (used when the OS allows it; the outcome is reported).  Both
clocks drive the same :meth:`ServoLoop.step`: pacing is the only difference.

Safety (see :mod:`palpation.safety`)
-------------------------------------
The passivity observer/controller (:mod:`palpation.passivity`) adds damping when a contact
has generated energy, before the envelope.

A ``DeviceError`` on read or write: the loop commands zero (best effort) and stops, reporting
the fault -- it never raises it.  NaN/inf in the device state or in the rendered force: a
fault, that tick writes zero and force returns by the engage rule.  A tick later than the
watchdog bound (``SafetyParams.watchdog_s``) is a stall: the held force fades out over
``stall_fade_s`` and the contact resumes, capped at its pre-trip force, or re-engages by the
engage rule (:mod:`palpation.safety` says exactly when).  On a real-time clock an independent
deadline (:class:`palpation.deadline.ForceDeadline`, a thread) commands zero when no force was
written for ``SafetyParams.deadline_s``; the loop sees it at its next write and treats it as a
stall that already reached zero.  Every such event is kept (``safety.events``) and goes into
the trace's metadata (``safety_events``).  On leaving :meth:`run` for any reason -- the end, a
fault, an exception, ``KeyboardInterrupt`` -- the device is commanded to zero.

Recording: the recorder's ring is drained between ticks (:meth:`run` does it; an outer loop
calling :meth:`step` calls :meth:`drain_recorder`), never inside one.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from devices.base import DeviceError, HapticDevice
from palpation.deadline import ForceDeadline
from palpation.params import positive
from palpation.passivity import PassivityController
from palpation.render import FREE, Proxy, RenderParams, check_params, render_contact
from palpation.safety import SafetyEnvelope, SafetyParams, event_dicts
from palpation.scene import Scene
from palpation.surface import Surface
from palpation.tissue import Tissue
from palpation.trace import TraceRecorder
from palpation.velocity import make_velocity_estimator

__all__ = ["ServoLoop", "ServoResult", "SimulatedClock", "RealTimeClock", "realtime_context", "TickInfo"]


class SimulatedClock:
    """Ticks back to back; tick ``k`` is at ``k * period_s``; lateness is always 0."""

    realtime = False

    def __init__(self, period_s: float = 1e-3):
        self.period_s = positive("clock period", period_s, "s")
        self._k = -1

    def start(self) -> None:
        """Reset to tick 0."""
        self._k = -1

    def wait(self) -> tuple[float, float]:
        """Advance to the next tick; returns (its nominal time, lateness) in seconds."""
        self._k += 1
        return self._k * self.period_s, 0.0


class RealTimeClock:
    """Paces ticks on the wall clock (hybrid sleep + spin, no catch-up bursts).

    Parameters
    ----------
    period_s : float
        Tick period (1 ms for 1 kHz).
    spin_s : float
        The last part of each wait that is spent spinning on ``perf_counter`` instead of
        sleeping (sleep wakes up 50-100 µs late on a typical Linux kernel).
    """

    realtime = True

    def __init__(self, period_s: float = 1e-3, spin_s: float = 3e-4):
        self.period_s = positive("clock period", period_s, "s")
        self.spin_s = float(spin_s)
        self.restarts = 0
        self._k = -1
        self._t0 = 0.0

    def start(self) -> None:
        """Tick 0 is due now."""
        self._k = -1
        self.restarts = 0
        self._t0 = time.perf_counter()

    def wait(self) -> tuple[float, float]:
        """Wait for the next tick's deadline; returns (nominal time, lateness) in seconds."""
        self._k += 1
        k = self._k
        period = self.period_s
        deadline = self._t0 + k * period
        now = time.perf_counter()
        remaining = deadline - now - self.spin_s
        if remaining > 0:
            time.sleep(remaining)
        while time.perf_counter() < deadline:
            pass
        now = time.perf_counter()
        lateness = now - deadline
        if lateness > period:  # stalled: restart the schedule from now, no burst of late ticks
            self._t0 = now - k * period
            self.restarts += 1
        return k * period, lateness


@contextlib.contextmanager
def realtime_context(fifo: bool = True, priority: int = 80) -> Iterator[dict]:
    """Real-time settings for the duration of a loop; yields a dict saying what was obtained.

    Disables ``gc`` (collecting once before), sets ``sys.setswitchinterval(1e-4)``, and
    (``fifo``) tries ``os.sched_setscheduler(0, SCHED_FIFO, priority)``.  Everything is
    restored on exit.
    """
    info: dict = {"gc_disabled": True, "switch_interval_s": 1e-4, "scheduler": "SCHED_OTHER"}
    gc_was_enabled = gc.isenabled()
    old_interval = sys.getswitchinterval()
    old_policy = None
    old_param = None
    gc.collect()
    gc.disable()
    sys.setswitchinterval(1e-4)
    if fifo and hasattr(os, "sched_setscheduler"):
        try:
            old_policy = os.sched_getscheduler(0)
            old_param = os.sched_getparam(0)
            prio = min(priority, os.sched_get_priority_max(os.SCHED_FIFO))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            info["scheduler"] = f"SCHED_FIFO {prio}"
        except (PermissionError, OSError) as exc:
            info["scheduler"] = f"SCHED_OTHER (SCHED_FIFO refused: {exc.strerror or exc})"
            old_policy = None
    try:
        yield info
    finally:
        if old_policy is not None:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, old_policy, old_param)
        sys.setswitchinterval(old_interval)
        if gc_was_enabled:
            gc.enable()


@dataclass
class TickInfo:
    """What the last :meth:`ServoLoop.step` did (kept on the loop as ``last_tick``, one object
    updated in place each tick: copy what must outlive the next tick)."""

    t_s: float = 0.0
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    render_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    proxy: Proxy = FREE
    compute_s: float = 0.0


@dataclass
class ServoResult:
    """Outcome of :meth:`ServoLoop.run`."""

    ticks: int = 0
    fault: str = ""
    safety_trips: int = 0
    watchdog_trips: int = 0
    device_cuts: int = 0
    nan_trips: int = 0
    deadline_trips: int = 0
    scheduler: str = ""
    clock_restarts: int = 0
    realtime: bool = False
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)


def _lost(proxy: Proxy) -> Proxy:
    """The proxy after a fault: out of contact, keeping the tissue's (finite) viscoelastic state."""
    state = proxy.viscous_m
    if state and all(math.isfinite(q) for q in state):
        return FREE._replace(viscous_m=state)
    return FREE


class ServoLoop:
    """One haptic loop: device, surface, contact model, safety envelope, recorder.

    Parameters
    ----------
    device : HapticDevice
        Opened by the caller (the loop never opens or closes it, but zeroes it on exit).
    surface : Surface
        Touchable surface in the device frame (:func:`palpation.scene.build_surface`).
    render_params : RenderParams
        Checked against the device's profile (:func:`palpation.render.check_params`):
        ``ValueError`` above its limits, :class:`~palpation.render.PassivityWarning` when the
        passivity bound is broken.
    scene : Scene, optional
        Used to record positions in the heightfield frame (identity if omitted).
    safety_params : SafetyParams, optional
    recorder : TraceRecorder, optional
        Receives one row per tick (see :data:`palpation.trace.COLUMNS`).
    period_s : float, optional
        Servo period; defaults to the device's nominal period.
    passivity : bool or dict
        Run the passivity observer/controller (:mod:`palpation.passivity`; default True),
        its damping capped at the device's ``damping_n_s_per_m``; a dict runs it with those
        keyword options of :class:`~palpation.passivity.PassivityController` (``law``,
        ``tolerance_j``, ... : the passivity benchmark's variants).
    record_timing : bool or None
        Record each tick's wall-clock computation time in the trace's ``compute_s`` column.
        ``None`` (default): only when :meth:`run` paces on a real-time clock, so that a
        simulated run's trace is reproducible bit for bit (``compute_s`` is 0 there).
    deadline : ForceDeadline, bool or None
        The independent force deadline.  ``None`` (default): :meth:`run` starts one of its own
        on a real-time clock (never on the simulated clock, whose runs stay deterministic);
        ``False``: none; a :class:`~palpation.deadline.ForceDeadline`: use that one (its owner
        starts and stops it; the servo process does).
    tissue : Tissue, optional
        Soft tissue under the surface (:mod:`palpation.tissue`, built for this device and
        scene); ``None`` (default): the rigid wall.  Its viscoelastic state travels in the
        proxy and is kept across safety trips (the skin does not forget a press when the
        device faults); its stored energy reaches the passivity observer through
        ``Proxy.stored_j``.
    """

    def __init__(self, device: HapticDevice, surface: Surface, render_params: RenderParams | None = None,
                 scene: Scene | None = None, safety_params: SafetyParams | None = None,
                 recorder: TraceRecorder | None = None, period_s: float | None = None,
                 passivity: bool | dict = True, record_timing: bool | None = None,
                 deadline: ForceDeadline | bool | None = None, tissue: Tissue | None = None):
        self.device = device
        self.tissue = tissue
        self.record_timing = record_timing
        self._timing = True if record_timing is None else bool(record_timing)
        #: Whether a tick whose own work outlasts the watchdog bound is a stall (set by :meth:`run`
        #: on a real-time clock and by the live loop; off on the simulated clock).
        self.in_tick_watchdog = False
        self.in_tick_stalls = 0
        self.surface = surface
        self.render_params = render_params or RenderParams()
        check_params(self.render_params, device.info, period_s)
        self.scene = scene or Scene(scale=1.0, height_gain=1.0)
        self.period_s = float(period_s or device.info.period_s)
        self.safety_params = safety_params or SafetyParams()
        self.safety = SafetyEnvelope(self.safety_params, device.info.max_force_n, self.period_s)
        self.recorder = recorder
        options = passivity if isinstance(passivity, dict) else {}
        self.passivity = (PassivityController(self.period_s, device.info.damping_n_s_per_m, **options)
                          if passivity is not False and passivity is not None else None)
        self.proxy: Proxy = FREE
        self.last_tick = TickInfo()
        self.fault = ""
        self.watchdog_trips = 0
        self.device_cuts = 0
        self.nan_trips = 0
        self.deadline_trips = 0
        self._deadline_option = deadline
        self.deadline: ForceDeadline | None = deadline if isinstance(deadline, ForceDeadline) else None
        self._pending: RenderParams | None = None
        self._stop = False
        self._velocity = make_velocity_estimator(self.period_s, device.info.encoder_resolution_m)
        ox, oy, oz = self.scene.origin_m
        self._frame = (ox, oy, oz, 1.0 / self.scene.scale, 1.0 / self.scene.z_scale)

    # -- control between ticks ---------------------------------------------------------------
    def update_params(self, render_params: RenderParams | None = None, **changes: float) -> None:
        """Queue new contact parameters (a whole :class:`RenderParams` or some fields).

        Applied at the start of the next tick.  Fields are validated now, and checked against
        the device's profile (:func:`palpation.render.check_params`: ``ValueError`` for a
        stiffness or damping above the device's maximum, a warning for a broken passivity bound).
        """
        base = render_params or self._pending or self.render_params
        params = base.with_changes(**changes) if changes else base
        check_params(params, self.device.info, self.period_s)
        self._pending = params

    def stop(self) -> None:
        """Ask :meth:`run` to end after the current tick."""
        self._stop = True

    # -- one tick ------------------------------------------------------------------------------
    def step(self, t_s: float = 0.0, lateness_s: float = 0.0) -> bool:
        """Run one tick; returns False when the loop must stop (a device fault, see ``fault``).

        ``t_s`` is the tick's nominal time, ``lateness_s`` how late it runs; a tick later than
        the watchdog bound is a stall (:meth:`SafetyEnvelope.stall`: the force fades out over
        ``stall_fade_s``, or is cut at once after a long stall).  On the real-time clock a tick
        whose own work outlasts the watchdog bound (a blocked read) is a stall too.
        """
        try:
            return self._step(t_s, lateness_s)
        except BaseException:  # a bug, a bad DeviceState, Ctrl-C: no force stays on the device
            with contextlib.suppress(Exception):
                self.device.zero()
            raise

    def _step(self, t_s: float, lateness_s: float) -> bool:
        t_start = time.perf_counter()
        if self._pending is not None:
            self.render_params, self._pending = self._pending, None
        device = self.device
        try:
            state = device.read()
        except DeviceError as exc:
            return self._device_fault(f"read failed: {type(exc).__name__}: {exc}", t_s)
        pos = state.position_m
        # ndarray.tolist() makes the three Python floats in 0.1 µs; a generator of float() takes 1 µs
        px, py, pz = pos.tolist() if type(pos) is np.ndarray and pos.ndim == 1 else (float(c) for c in pos)
        finite = math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)
        vel = state.velocity_m_s
        if vel is None:
            if finite:
                vx, vy, vz = self._velocity.update(px, py, pz)
            else:
                self._velocity = make_velocity_estimator(self.period_s, device.info.encoder_resolution_m)
                vx = vy = vz = 0.0
        else:
            vx, vy, vz = vel.tolist() if type(vel) is np.ndarray and vel.ndim == 1 else (float(c) for c in vel)
        safety = self.safety
        if not (finite and math.isfinite(vx) and math.isfinite(vy) and math.isfinite(vz)):
            self.nan_trips += 1
            self.proxy = _lost(self.proxy)
            render_force = (math.nan, math.nan, math.nan)
            out = safety.fault("non-finite device state", "nan", t_s)
            if self.passivity is not None:
                self.passivity.reset()
        else:
            params = self.render_params
            render_force, proxy = render_contact(self.surface, (px, py, pz), (vx, vy, vz),
                                                 self.proxy, params, self.tissue)
            self.proxy = proxy
            pc = self.passivity
            if pc is not None:  # book every interval, stalled ones above all (their held force did work)
                pc.observe(px, py, pz, safety.output, proxy, params.stiffness_n_per_m, render_force)
            if not (math.isfinite(render_force[0]) and math.isfinite(render_force[1])
                    and math.isfinite(render_force[2])):
                self.nan_trips += 1
                self.proxy = _lost(self.proxy)
                out = safety.fault("non-finite force rendered", "nan", t_s)
                if pc is not None:
                    pc.reset()
            elif state.force_cut:  # the firmware zeroed the motors: force returns by the engage rule only
                self.device_cuts += 1
                out = safety.fault("device cut the force (its keep-alive watchdog tripped)", "device_cut", t_s)
            elif lateness_s > self.safety_params.watchdog_s:
                self.watchdog_trips += 1
                out = safety.stall(f"watchdog: tick {lateness_s * 1e3:.2f} ms late", lateness_s, t_s=t_s)
            else:
                fx, fy, fz = render_force
                if pc is not None:
                    dx, dy, dz = pc.force(vx, vy, vz)
                    fx, fy, fz = fx + dx, fy + dy, fz + dz
                out = safety.filter(fx, fy, fz, t_s)
                if self.in_tick_watchdog:  # real-time clock only: simulated runs stay deterministic
                    took_s = time.perf_counter() - t_start
                    if took_s > self.safety_params.watchdog_s:  # stalled inside this tick (a blocked read)
                        self.in_tick_stalls += 1
                        out = safety.stall(f"watchdog: tick took {took_s * 1e3:.2f} ms", took_s, t_s=t_s)
        try:
            deadline = self.deadline
            if deadline is None:
                device.write_force(np.array(out))
            else:
                with deadline.lock:
                    if deadline.fired:  # zeroed from the deadline's thread while this tick stalled
                        out = self._deadline_fired(deadline, t_s)
                    device.write_force(np.array(out))
                    deadline.fed()
        except DeviceError as exc:
            return self._device_fault(f"write failed: {type(exc).__name__}: {exc}", t_s)
        compute = time.perf_counter() - t_start
        proxy = self.proxy
        tick = self.last_tick  # updated in place: no object made per tick
        tick.t_s, tick.force_n, tick.render_force_n, tick.proxy, tick.compute_s = t_s, out, render_force, proxy, compute
        recorder = self.recorder
        if recorder is not None:
            ox, oy, oz, inv_s, inv_zs = self._frame
            pc = self.passivity
            if proxy[3]:  # in contact: the proxy point (Proxy.x, .y, .z)
                qx, qy, qz = proxy[0], proxy[1], proxy[2]
            else:
                qx, qy, qz = px, py, pz
            contact = proxy.contact
            recorder.append((
                t_s,
                (px - ox) * inv_s, (py - oy) * inv_s, (pz - oz) * inv_zs,
                (qx - ox) * inv_s, (qy - oy) * inv_s, (qz - oz) * inv_zs,
                out[0], out[1], out[2],
                1.0 if contact else 0.0,
                lateness_s,
                render_force[0], render_force[1], render_force[2],
                vx * inv_s, vy * inv_s, vz * inv_zs,
                1.0 if proxy.sticking else 0.0,
                1.0 if safety.engaged else 0.0,
                safety.scale,
                compute if self._timing else 0.0,
                pc.created_j if pc is not None else 0.0,
                pc.damping_n_s_per_m if pc is not None else 0.0,
            ))
        return True

    def _deadline_fired(self, deadline: ForceDeadline, t_s: float) -> tuple[float, float, float]:
        deadline.fired = False
        self.deadline_trips += 1
        silent_s = deadline.fired_at - deadline.last_write
        return self.safety.stall(f"deadline: no force written for {silent_s * 1e3:.1f} ms, zero commanded "
                                 "from the deadline thread", time.monotonic() - deadline.last_write,
                                 zeroed=True, kind="deadline", t_s=t_s)

    def drain_recorder(self) -> None:
        """Move the recorder's full chunks out of its ring (between ticks; cheap when none)."""
        recorder = self.recorder
        if recorder is not None and recorder.pending:
            recorder.drain()

    def note_events(self) -> None:
        """Write the safety events so far into the recorder's metadata (``safety_events``)."""
        if self.recorder is not None:
            self.recorder.metadata["safety_events"] = event_dicts(self.safety.events)

    def _device_fault(self, message: str, t_s: float) -> bool:
        self.fault = message
        self.safety.fault(message, "fault", t_s)
        self._zero_device()
        return False

    def _zero_device(self) -> None:
        """Command zero force, best effort (a device that is gone cannot be helped)."""
        with contextlib.suppress(DeviceError):
            self.device.zero()

    # -- the stand-alone loop ------------------------------------------------------------------
    def run(self, clock: SimulatedClock | RealTimeClock | None = None, duration_s: float | None = None,
            max_ticks: int | None = None, fifo: bool = True) -> ServoResult:
        """Run ticks until ``duration_s`` (nominal time), ``max_ticks``, a device that reports
        ``finished``, :meth:`stop`, or a fault.  Always leaves the device at zero force.

        A ``KeyboardInterrupt`` zeroes the device and propagates (the trace recorded so far
        stays in the recorder).
        """
        clock = clock or SimulatedClock(self.period_s)
        result = ServoResult(realtime=bool(clock.realtime))
        self._stop = False
        self._timing = bool(clock.realtime) if self.record_timing is None else bool(self.record_timing)
        self.in_tick_watchdog = bool(clock.realtime)
        context = realtime_context(fifo=fifo) if clock.realtime else contextlib.nullcontext({"scheduler": "simulated"})
        own_deadline = None
        if self.deadline is None and self._deadline_option is None and clock.realtime:
            own_deadline = ForceDeadline(self.device.emergency_zero, self.safety_params.deadline_s)
            self.deadline = own_deadline
        wall_start = time.perf_counter()
        try:
            if own_deadline is not None:
                own_deadline.start()
            with context as rt_info:
                result.scheduler = rt_info["scheduler"]
                clock.start()
                wait, step, device = clock.wait, self.step, self.device  # hoisted: looked up once
                ticks = 0
                try:
                    while not self._stop:
                        if max_ticks is not None and ticks >= max_ticks:
                            break
                        t_s, lateness = wait()
                        if duration_s is not None and t_s >= duration_s:
                            break
                        ok = step(t_s, lateness)
                        ticks += 1
                        if not ok or getattr(device, "finished", False):
                            break
                        recorder = self.recorder
                        if recorder is not None and recorder.pending:
                            recorder.drain()
                finally:
                    result.ticks = ticks
        finally:
            if own_deadline is not None:
                own_deadline.stop()
                self.deadline = None
            self._zero_device()
            self.note_events()
            result.deadline_trips = self.deadline_trips
            result.wall_s = time.perf_counter() - wall_start
            result.fault = self.fault
            result.safety_trips = self.safety.trips
            result.watchdog_trips = self.watchdog_trips
            result.device_cuts = self.device_cuts
            result.nan_trips = self.nan_trips
            result.clock_restarts = getattr(clock, "restarts", 0)
        return result
