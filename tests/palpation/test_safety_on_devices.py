"""Fault injection through every device kind: the force the *mechanism* receives is asserted.

Kinds: ``direct`` (the mechanism is the device, in process), the DIY serial emulator and the
Inverse3 emulator (each over a pty, in its own thread), the HID emulator (emulated hidapi),
and the simulated stylus of ``palpate --sim``.  Stalls are injected by a clock that reports
late ticks; deadline tests stall the loop for real on the real-time clock.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from devices.base import DeviceInfo, DeviceState, HapticDevice, load_profile
from devices.emulators.diy import diy_emulator
from devices.emulators.hid import hid_emulator
from devices.emulators.inverse3 import inverse3_emulator
from devices.registry import open_device
from palpation.render import RenderParams
from palpation.safety import SafetyParams
from palpation.servo import RealTimeClock, ServoLoop, SimulatedClock
from palpation.surface import Surface
from palpation.trace import TraceRecorder

K = 800.0
KINDS = ["direct", "diy", "inverse3", "hid"]


class Hand(HapticDevice):
    """A stylus held at ``centre + (0, 0, path(k))`` (k = reads so far); records every force it gets."""

    def __init__(self, info: DeviceInfo, path) -> None:
        self._info = info
        self.centre = np.asarray(info.workspace_centre_m, dtype=float)
        self.path = path
        self.k = 0
        self.forces: list[np.ndarray] = []
        self._is_open = False

    @property
    def info(self) -> DeviceInfo:
        return self._info

    def open(self) -> None:
        self._is_open = True

    def close(self) -> None:
        self._is_open = False

    def read(self) -> DeviceState:
        p = self.centre + np.array([0.0, 0.0, self.path(self.k)])
        self.k += 1
        return DeviceState(self.k * 1e-3, p, np.zeros(3))

    def write_force(self, force_n) -> None:
        self.forces.append(np.asarray(force_n, dtype=float).copy())


class LateClock(SimulatedClock):
    """The simulated clock, with ``lateness_s`` reported on the ticks in ``late``."""

    def __init__(self, late: set[int], lateness_s: float = 0.008) -> None:
        super().__init__(1e-3)
        self.late, self.lateness_s = set(late), lateness_s

    def wait(self):
        t, _ = super().wait()
        return t, (self.lateness_s if self._k in self.late else 0.0)


def _info(kind: str) -> DeviceInfo:
    base = load_profile("inverse3" if kind == "inverse3" else "sim")
    return DeviceInfo(**{**base.__dict__, "name": f"{kind} hand"})


@pytest.fixture
def connect(tmp_path):
    """``connect(kind, path)`` -> (device to drive, the Hand behind it)."""
    started = []

    def build(kind: str, path):
        info = _info(kind)
        hand = Hand(info, path)
        if kind == "direct":
            return hand, hand
        if kind == "hid":
            backend, fw = hid_emulator(mechanism=hand, info=info, keepalive_ms=1000)
            hand.core = fw.core
            return open_device("hid:1209:0001", backend=backend, timeout_ms=500), hand
        if kind == "diy":
            emu = diy_emulator(mechanism=hand, info=info, keepalive_ms=1000, link_path=tmp_path / "ttyDIY")
        else:
            emu = inverse3_emulator(mechanism=hand, link_path=tmp_path / "ttyI3")
        emu.start()
        started.append(emu)
        hand.emu, hand.core = emu, emu.core
        return open_device(f"serial:{emu.port}?protocol={kind}", timeout_ms=500, handshake_timeout_s=1.0), hand

    yield build
    for emu in started:
        emu.stop()


def _surface_at(z_m: float, info: DeviceInfo) -> Surface:
    cx, cy, _ = info.workspace_centre_m
    return Surface(np.full((9, 9), z_m), (5e-3, 5e-3), origin=(cx - 0.02, cy - 0.02))


def _loop(device, safety=None, recorder=None, **kw):
    surface = _surface_at(float(device.info.workspace_centre_m[2]), device.info)
    return ServoLoop(device, surface, RenderParams(stiffness_n_per_m=K, damping_n_s_per_m=0.0),
                     safety_params=safety or SafetyParams(ramp_s=0.05), passivity=False, recorder=recorder, **kw)


@pytest.mark.parametrize("kind", KINDS)
def test_late_ticks_never_engage_a_deep_contact(connect, kind):
    """The issue's case: the stylus 17 mm below the skin from the start, ticks now and then late."""
    device, hand = connect(kind, lambda k: -0.017)
    late = {40, 41, 90, 150, 151, 152, 230}
    with device:
        result = _loop(device).run(LateClock(late), max_ticks=300)
    assert result.fault == "" and result.watchdog_trips == len(late)
    assert len(hand.forces) > 250 and np.all(np.array(hand.forces) == 0.0)


@pytest.mark.parametrize("kind", KINDS)
def test_a_brief_stall_resumes_at_most_the_force_before(connect, kind):
    """1 N contact, a late tick, then the stylus sinks to 2 N asked: the mechanism never gets more than 1 N."""
    def path(k):
        return 0.001 if k < 5 else (-0.00125 if k < 300 else -0.0025)

    device, hand = connect(kind, path)
    with device:
        loop = _loop(device)
        result = loop.run(LateClock({300}), max_ticks=700)
    forces = np.linalg.norm(np.array(hand.forces), axis=1)
    before = forces[:300].max()
    assert before == pytest.approx(1.0, abs=1e-5)
    assert result.watchdog_trips == 1
    assert forces[300:].max() <= before + 1e-5            # 2 N asked: never above the 1 N before
    assert forces[600:690].min() == pytest.approx(before, abs=1e-5)  # ... and the contact did resume
    kinds = [e[1] for e in loop.safety.events]
    assert kinds[:3] == ["engaged", "watchdog", "resumed"]


class CutBetweenPackets:
    """The host's device, with the firmware's keep-alive timer firing between two packets: just
    before the host's ``cut_at``-th force command (the host never learns of it but by the
    status bit; its own clock sees no stall).  Everything else is the device's own."""

    def __init__(self, device, core, cut_at: int) -> None:
        self._device, self._core, self._cut_at, self._writes = device, core, cut_at, 0

    def write_force(self, force_n) -> None:
        self._writes += 1
        if self._writes == self._cut_at:
            self._core.watchdog(math.inf)  # poll() between frames: no host packet for too long
        self._device.write_force(force_n)

    def __getattr__(self, name):
        return getattr(self._device, name)


def _run_with_a_firmware_cut(connect, kind, path, cut_at: int, ticks: int):
    """Run ``ticks`` ticks on ``kind`` with the firmware's keep-alive firing before force command
    ``cut_at``; returns the loop, its result and the force magnitudes the mechanism received."""
    device, hand = connect(kind, path)
    with device:
        loop = _loop(CutBetweenPackets(device, hand.core, cut_at))
        result = loop.run(SimulatedClock(1e-3), max_ticks=ticks)
    return loop, result, np.linalg.norm(np.array(hand.forces), axis=1)


@pytest.mark.parametrize("kind", ["diy", "hid"])
def test_a_cut_by_the_firmware_watchdog_returns_only_by_the_engage_rule(connect, kind):
    """1 N contact; the firmware's own keep-alive watchdog cuts the motors (STATUS_WATCHDOG) while
    the host thinks all is well.  The host must take the force as off: the stylus is still 1.25 mm
    deep (asking 1 N), so the engage rule never passes and every command after the cut is zero;
    without the rule the next 1 N command would switch the motors back on at full force."""
    def path(k):
        return 0.001 if k < 5 else -0.00125

    loop, result, forces = _run_with_a_firmware_cut(connect, kind, path, cut_at=300, ticks=600)
    assert forces[:290].max() == pytest.approx(1.0, abs=1e-5)
    assert result.fault == "" and result.device_cuts == 1 and result.watchdog_trips == 0
    after = forces[310:]
    assert len(after) > 250 and np.all(after == 0.0)
    kinds = [e[1] for e in loop.safety.events]
    assert kinds == ["engaged", "device_cut"]


@pytest.mark.parametrize("kind", ["diy", "hid"])
def test_after_a_firmware_cut_force_ramps_back_in_once_the_stylus_lifts(connect, kind):
    """The same cut, then the stylus leaves the skin and presses again: force comes back through the
    engage rule and the envelope's slew limit (never a step to the full force)."""
    def path(k):
        return 0.001 if k < 5 else (-0.00125 if k < 320 else (0.001 if k < 400 else -0.00125))

    loop, result, forces = _run_with_a_firmware_cut(connect, kind, path, cut_at=300, ticks=700)
    assert result.device_cuts == 1
    assert np.all(forces[305:400] == 0.0)
    back = forces[400:]
    assert back.max() == pytest.approx(1.0, abs=1e-5)      # the contact did come back ...
    first = int(np.argmax(back > 0))
    assert back[first] <= loop.safety.max_step_n + 1e-6 < 1.0  # ... rate-limited in, never a step to 1 N
    assert [e[1] for e in loop.safety.events][:3] == ["engaged", "device_cut", "engaged"]


@pytest.mark.parametrize("kind", KINDS)
def test_the_deadline_zeroes_the_device_while_the_loop_is_stalled(connect, kind):
    """A stall of 40 ms or more inside a tick on the real-time clock: the deadline thread commands zero
    through the device during it; what comes after never exceeds the force before."""
    def path(k):
        return 0.001 if k < 5 else -0.00125

    inner, hand = connect(kind, path)

    class Stalling(HapticDevice):
        """The driver, with the loop stalled for 40 ms before the read of tick 200."""

        def __init__(self):
            self.reads = 0
            self.zero_seen_in_stall = False

        info = property(lambda self: inner.info)
        open = lambda self: inner.open()  # noqa: E731
        close = lambda self: inner.close()  # noqa: E731
        write_force = lambda self, f: inner.write_force(f)  # noqa: E731
        emergency_zero = lambda self: inner.emergency_zero()  # noqa: E731

        def read(self):
            self.reads += 1
            if self.reads == 200:  # stall at least 40 ms, up to 2 s on a very loaded machine
                n = len(hand.forces)
                t_end, t_min = time.monotonic() + 2.0, time.monotonic() + 0.04
                while time.monotonic() < t_end and (time.monotonic() < t_min or not self.zero_seen_in_stall):
                    time.sleep(0.005)
                    self.zero_seen_in_stall = any(not f.any() for f in hand.forces[n:])
            return inner.read()

    device = Stalling()
    recorder = TraceRecorder()
    with device:
        loop = _loop(device, recorder=recorder, safety=SafetyParams(ramp_s=0.02))
        result = loop.run(RealTimeClock(1e-3), max_ticks=400, fifo=False)
    forces = np.linalg.norm(recorder.trace().vec("force", "n"), axis=1)
    assert result.deadline_trips >= 1, result
    assert device.zero_seen_in_stall
    assert forces[199] == 0.0 or forces[199] <= forces[198]   # the stalled tick wrote no fresh force
    assert forces[200:].max() <= forces[:199].max() + 1e-6
    assert "deadline" in [e["kind"] for e in recorder.metadata["safety_events"]]


def test_sim_stylus_press_resumes_capped_after_a_stall():
    """The simulated stylus of palpate --sim pressing 1 N: a late tick mid-hold."""
    from depth.estimation.heightfield import load_heightfield
    from palpation.samples import sample_heightfield_path
    from palpation.simulate import simulate

    hf = load_heightfield(sample_heightfield_path())
    clean = simulate(hf, "press", duration_s=2.0)
    f_clean = np.linalg.norm(clean.trace.vec("force", "n"), axis=1)
    stall_at = int(np.argmax(f_clean > 0.99)) + 100
    sim = simulate(hf, "press", duration_s=2.0, clock=LateClock({stall_at}, 0.01))
    force = np.linalg.norm(sim.trace.vec("force", "n"), axis=1)
    assert sim.result.watchdog_trips == 1
    np.testing.assert_array_equal(force[:stall_at], f_clean[:stall_at])
    before = force[stall_at - 1]
    assert force[stall_at] < before and force[stall_at + 9] == 0.0      # faded within 10 ms
    assert force[stall_at:stall_at + 300].max() <= before + 1e-9
    assert force[stall_at + 300] > 0.5 * before                           # resumed in the hold
    kinds = [e["kind"] for e in sim.trace.metadata["safety_events"]]
    assert kinds[:3] == ["engaged", "watchdog", "resumed"]


@pytest.mark.parametrize("kind", ["diy", "inverse3"])
def test_a_device_answering_late_now_and_then_never_engages_a_deep_contact(connect, kind):
    """The issue's reproduction on the real-time clock: the emulator answers every 40th request
    8 ms late (those ticks stall, the next are late, the deadline fires), the stylus sits 17 mm
    deep: no force, ever."""
    device, hand = connect(kind, lambda k: -0.017)
    hand.emu.inject(late_every=40, late_s=0.008)
    with device:
        result = _loop(device, safety=SafetyParams()).run(RealTimeClock(1e-3), max_ticks=400, fifo=False)
    assert result.fault == "" and result.watchdog_trips + result.deadline_trips >= 5
    assert len(hand.forces) > 350 and np.all(np.array(hand.forces) == 0.0)
