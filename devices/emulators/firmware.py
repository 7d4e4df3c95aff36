"""What every emulated device shares: a mechanism, the force it applies, its watchdog, its faults.

The *mechanism* is anything with ``read() -> DeviceState`` and ``write_force(f)`` (a
:class:`ScriptedMechanism`, or any :class:`devices.base.HapticDevice` such as the simulated
stylus).  The emulated firmware forwards the host's calls to it one for one: a state request
becomes ``read()``, a force command becomes ``write_force(f); read()``.  So the mechanism
advances exactly once per answered request, and a run through an emulator sees the very
sequence of calls a direct run would (lockstep, deterministic, whatever the wall clock does).

:class:`Faults` are the knobs a test turns; the transport harness (pty or HID) applies them to
the bytes of each answer.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, fields

import numpy as np

from devices.base import DeviceInfo, DeviceState
from devices.framing import STATUS_CLAMPED, STATUS_FORCE_ON, STATUS_WATCHDOG

__all__ = ["Faults", "FirmwareCore", "ScriptedMechanism"]


@dataclass
class Faults:
    """Fault-injection knobs (counters count down as answers go out).

    ``garbage_replies`` answers get ``garbage_bytes`` random bytes in front; ``corrupt_replies``
    answers get one byte damaged; ``truncate_replies`` answers are cut to half; ``drop_replies``
    requests go unanswered; ``delay_s`` delays every answer; ``no_handshake`` ignores hello /
    wake-up; ``glitch_samples`` states carry ``glitch_offset_m`` added to the position (an
    encoder glitch); a heartbeat frame goes out before every ``heartbeat_every``-th answer;
    serial emulators: every ``late_every``-th answer goes out ``late_s`` late (a device that
    answers late now and then); HID only: ``ignore_forces`` FORCE reports are answered but not applied (the echoed seq
    stays behind), ``echo_seq_offset`` is added to every echoed seq.
    """

    garbage_bytes: int = 0
    garbage_replies: int = 0
    corrupt_replies: int = 0
    truncate_replies: int = 0
    drop_replies: int = 0
    delay_s: float = 0.0
    no_handshake: bool = False
    glitch_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    glitch_samples: int = 0
    heartbeat_every: int = 0
    late_every: int = 0
    late_s: float = 0.0
    ignore_forces: int = 0
    echo_seq_offset: int = 0
    seed: int = 0
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0), repr=False)

    def set(self, **knobs) -> None:
        names = {f.name for f in fields(self)} - {"rng"}
        for key, value in knobs.items():
            if key not in names:
                raise ValueError(f"unknown fault knob {key!r}; known: {', '.join(sorted(names))}")
            setattr(self, key, value)
        if "seed" in knobs:
            self.rng = np.random.default_rng(int(knobs["seed"]))

    def take(self, counter: str) -> bool:
        """Use up one of ``counter``; True when the fault applies to this answer."""
        left = getattr(self, counter)
        if left > 0:
            setattr(self, counter, left - 1)
            return True
        return False


class FirmwareCore:
    """Force, watchdog and mechanism of an emulated device (thread-safe).

    Parameters
    ----------
    mechanism : object with ``read()`` and ``write_force(f)``
    info : DeviceInfo
        What the firmware reports about itself (name, limits, rate).
    keepalive_s : float
        Silence after which the firmware drops its force (the host keep-alive), seconds.
    """

    def __init__(self, mechanism, info: DeviceInfo, keepalive_s: float = 0.1) -> None:
        self.mechanism = mechanism
        self.info = info
        self.keepalive_s = float(keepalive_s)
        self.lock = threading.RLock()
        self.faults = Faults()
        self._force = np.zeros(3)
        self._last_host: float | None = None
        self.watchdog_tripped = False
        self.clamped = False
        self.answers = 0

    @property
    def applied_force(self) -> np.ndarray:
        """The force the motors produce now (N, project frame)."""
        with self.lock:
            return self._force.copy()

    def host_seen(self, now: float) -> None:
        with self.lock:
            self._last_host = now

    def command_force(self, force_n: np.ndarray) -> None:
        """Apply a host force, clamped to the device's limit.

        After a keep-alive cut the force stays zero, and the watchdog bit set, until the host
        commands zero (``devices/PROTOCOL.md``, rule 4): a host that missed the cut cannot switch
        the motors back on with its next command.
        """
        with self.lock:
            f = np.asarray(force_n, dtype=np.float64)
            norm = float(np.linalg.norm(f))
            if self.watchdog_tripped and norm > 0.0:  # latched: the motors stay off
                self.clamped = False
                self._force = np.zeros(3)
                self.mechanism.write_force(self._force)
                return
            self.clamped = norm > self.info.max_force_n
            if self.clamped:
                f = f * (self.info.max_force_n / norm)
            self._force = f
            self.watchdog_tripped = False
            self.mechanism.write_force(f)

    def sample(self) -> DeviceState:
        """The mechanism's state as the firmware reports it (with any injected glitch)."""
        with self.lock:
            state = self.mechanism.read()
            self.answers += 1
            if self.faults.take("glitch_samples"):
                state = DeviceState(state.t_s, np.asarray(state.position_m) + np.asarray(self.faults.glitch_offset_m),
                                    state.velocity_m_s, state.buttons)
            return state

    def watchdog(self, now: float) -> None:
        """Drop the force when the host has been silent for longer than the keep-alive."""
        with self.lock:
            if (self._last_host is not None and now - self._last_host > self.keepalive_s
                    and np.any(self._force != 0.0)):
                self.zero_force()
                self.watchdog_tripped = True

    def zero_force(self) -> None:
        """Motors off.  The mechanism hears of forces only through host commands (each one a
        tick of a lockstep mechanism), so it is not called here."""
        with self.lock:
            self._force = np.zeros(3)

    def start_session(self) -> None:
        """A host opened a session (HELLO, or the HID description read): force off, latch cleared."""
        with self.lock:
            self.zero_force()
            self.watchdog_tripped = False

    def power_off(self) -> None:
        """Unplugged: the motors lose power."""
        with self.lock:
            self.zero_force()
            self._last_host = None

    def status_bits(self) -> int:
        with self.lock:
            return ((STATUS_FORCE_ON if np.any(self._force != 0.0) else 0)
                    | (STATUS_WATCHDOG if self.watchdog_tripped else 0) | (STATUS_CLAMPED if self.clamped else 0))

    def time_to_watchdog(self, now: float) -> float:
        with self.lock:
            if self._last_host is None or not np.any(self._force != 0.0):
                return math.inf
            return max(0.0, self._last_host + self.keepalive_s - now)


class ScriptedMechanism:
    """A stylus held by a compliant hand that follows a slow Lissajous path.

    Each ``read()`` advances time by one period ``1 / rate_hz``; the position is the path plus
    the hand's give under the applied force, which relaxes towards ``f / hand_stiffness_n_per_m``
    with time constant ``hand_tau_s`` (the hand yields to the rendered force, as a hand does:
    not in one tick), so states react to forces and stay deterministic.
    """

    def __init__(self, info: DeviceInfo, amplitude_m: float = 0.01, period_s: float = 2.0,
                 hand_stiffness_n_per_m: float = 400.0, hand_tau_s: float = 0.03) -> None:
        self.centre = info.workspace_centre_m
        self.dt = info.period_s
        self.amplitude_m = float(amplitude_m)
        self.omega = 2.0 * math.pi / float(period_s)
        self.hand_k = float(hand_stiffness_n_per_m)
        self.alpha = min(1.0, self.dt / float(hand_tau_s))
        self.t = 0.0
        self.force = np.zeros(3)
        self.give = np.zeros(3)

    def write_force(self, force_n) -> None:
        self.force = np.asarray(force_n, dtype=np.float64).copy()

    def read(self) -> DeviceState:
        self.t += self.dt
        self.give += self.alpha * (self.force / self.hand_k - self.give)
        w, a, t = self.omega, self.amplitude_m, self.t
        path = np.array([a * math.sin(w * t), a * math.sin(2 * w * t) / 2, -a * (1 - math.cos(w * t)) / 2])
        vel = np.array([a * w * math.cos(w * t), a * w * math.cos(2 * w * t), -a * w * math.sin(w * t) / 2])
        return DeviceState(t_s=self.t, position_m=self.centre + path + self.give,
                           velocity_m_s=vel)


def now() -> float:
    """The emulators' clock."""
    return time.monotonic()
