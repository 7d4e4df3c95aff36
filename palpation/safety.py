"""The safety envelope between the contact model and the device.

Every force the servo loop writes passes :class:`SafetyEnvelope`.  Its promises, each proved
by a fault-injection test in ``tests/palpation/test_safety.py`` (and, on every device kind,
``tests/palpation/test_safety_on_devices.py``):

* **Clamp**: the output's magnitude never exceeds ``max_force_n`` (the device's continuous
  maximum unless set lower); the direction is kept.
* **Rate limit**: ``|F_k - F_{k-1}| <= max_rate_n_per_s * T`` on every tick, with two
  exceptions: a *fault* cuts to zero at once, and a *stall fade* steps down by
  ``|F_trip| T / stall_fade_s`` per tick (0.1 N for 1 N and the default 10 ms; above the rate
  limit only for forces over ``max_rate_n_per_s * stall_fade_s`` = 2 N).
* **Engage**: the output is zero until the requested force has been below
  ``engage_below_n`` for ``engage_ticks`` consecutive ticks (stylus out of contact or barely
  touching: CHAI3D uses 3 ticks below 0.2 N).  This holds at start, after every fault and
  after every stall that cannot resume (below).
* **Ramp-in**: once engaged, the output is scaled by a factor rising linearly from 0 to 1 over
  ``ramp_s`` seconds.
* **Faults cut at once** (:meth:`fault`: a device error, NaN/inf in the state or in the force):
  the output is zero on that tick and the envelope disengages; force comes back only by the
  engage rule (the proxy was lost, the stylus may be deep in the skin).
* **Stalls fade, then resume or re-engage** (:meth:`stall`: a tick later than the watchdog
  bound, or the independent deadline of :mod:`palpation.deadline` having zeroed the device):
  the force held before the trip fades linearly to zero over ``stall_fade_s`` (the requested
  force is not followed meanwhile; if the deadline already zeroed the device, it is zero at
  once).  Then:

  - if the envelope was *engaged* when the stall began and every late tick of it was at most
    ``resume_max_stall_s`` late (a brief stall in an ongoing contact), the force ramps back in
    over ``resume_ramp_s`` **capped at the force magnitude in effect before the trip**
    (``cap_n``; repeated trips only lower the cap).  The cap lifts once the requested force
    has come down to ``max(cap_n, engage_below_n)`` -- from then on the request is followed
    as usual (rate-limited): never more than before the trip, nor more than the engage rule
    would allow;
  - otherwise (the envelope was not engaged -- e.g. the stylus sat deep in the skin from the
    start --, or the stall was long) the envelope is disengaged and only the engage rule
    brings force back: a stall never engages a contact that was not engaged.

* **Events**: every trip, every engage and every resume is kept in :attr:`events` as
  ``(t_s, kind, detail, force_before_n, force_after_n)`` (magnitudes in newtons), for the
  trace's metadata, the run summary and the viewer's HUD (:func:`event_dicts`).  Appending
  an event is the only allocation the envelope makes, and only on such a transition.

The envelope is plain state and arithmetic on a few floats; it never touches the device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

from palpation.params import integer_at_least, non_negative, positive

__all__ = ["SafetyParams", "SafetyEnvelope", "SafetyEvent", "event_dicts", "event_fields", "event_summary",
           "EVENT_KINDS"]

#: event kinds: trips (``fault``, ``nan``, ``watchdog``, ``deadline``, ``device_cut``: the device's
#: own firmware watchdog cut the force) and the returns of force; append only (the HUD codes index it)
EVENT_KINDS = ("fault", "nan", "watchdog", "deadline", "engaged", "resumed", "cap_lifted", "device_cut")

#: one safety event: (t_s, kind, detail, |F| before (N), |F| after (N))
SafetyEvent = tuple[float, str, str, float, float]

_OFF, _ON, _FADE = 0, 1, 2


@dataclass(frozen=True)
class SafetyParams:
    """Limits of the safety envelope (SI units).

    Parameters
    ----------
    max_force_n : float or None
        Clamp on the force magnitude, N; ``None`` (default) = the device's ``max_force_n``.
    max_rate_n_per_s : float
        Largest force change per second (default 200 N/s: 0.2 N per 1 ms tick; a 1 N press at
        the default 0.8 N/mm builds up in 5 ms, faster than a stylus touches down).
    ramp_s : float
        Ramp-in time after engaging, s (default 0.5; the simulated strokes hover longer than
        that before touching down).
    engage_below_n, engage_ticks : float, int
        Engage once the requested force was below ``engage_below_n`` for ``engage_ticks``
        consecutive ticks (defaults 0.2 N and 3, as CHAI3D).
    watchdog_s : float
        A tick starting later than this against its schedule is a stall (default 5 ms, five
        periods: the force on the device has been stale that long).
    deadline_s : float
        The independent deadline (:class:`palpation.deadline.ForceDeadline`, real-time runs):
        zero is commanded from another thread when no force was written for this long
        (default 5 ms).
    stall_fade_s : float
        A stall fades the held force to zero over this long (default 10 ms; 0 = cut at once).
    resume_max_stall_s : float
        A stall whose late ticks were all at most this late may resume the contact it
        interrupted (default 50 ms); a longer one goes through the engage rule.
    resume_ramp_s : float
        Ramp-in time of a resumed contact, s (default 0.1).
    """

    max_force_n: float | None = None
    max_rate_n_per_s: float = 200.0
    ramp_s: float = 0.5
    engage_below_n: float = 0.2
    engage_ticks: int = 3
    watchdog_s: float = 0.005
    deadline_s: float = 0.005
    stall_fade_s: float = 0.010
    resume_max_stall_s: float = 0.050
    resume_ramp_s: float = 0.1

    def __post_init__(self) -> None:
        positive("SafetyParams.max_force_n", self.max_force_n, "N", optional=True)
        positive("SafetyParams.max_rate_n_per_s", self.max_rate_n_per_s, "N/s")
        positive("SafetyParams.engage_below_n", self.engage_below_n, "N")
        positive("SafetyParams.watchdog_s", self.watchdog_s, "s")
        positive("SafetyParams.deadline_s", self.deadline_s, "s")
        non_negative("SafetyParams.ramp_s", self.ramp_s, "s")
        non_negative("SafetyParams.stall_fade_s", self.stall_fade_s, "s")
        non_negative("SafetyParams.resume_max_stall_s", self.resume_max_stall_s, "s")
        non_negative("SafetyParams.resume_ramp_s", self.resume_ramp_s, "s")
        integer_at_least("SafetyParams.engage_ticks", self.engage_ticks, 1)


class SafetyEnvelope:
    """Stateful force filter enforcing :class:`SafetyParams` (see the module docstring).

    Parameters
    ----------
    params : SafetyParams
    device_max_force_n : float
        The device's continuous maximum; the clamp is the smaller of this and
        ``params.max_force_n``.
    period_s : float
        Servo period ``T`` (for the rate limit, the ramps and the fade).
    """

    def __init__(self, params: SafetyParams, device_max_force_n: float, period_s: float):
        self.params = params
        limit = float(device_max_force_n)
        if params.max_force_n is not None:
            limit = min(limit, params.max_force_n)
        self.max_force_n = limit
        self.period_s = float(period_s)
        self.max_step_n = params.max_rate_n_per_s * self.period_s
        self._engage_ramp = _ramp_step(params.ramp_s, self.period_s)
        self._resume_ramp = _ramp_step(params.resume_ramp_s, self.period_s)
        self._ramp_step = self._engage_ramp
        self.scale = 0.0
        self.cap_n = math.inf
        self.trips = 0
        self.last_trip = ""
        self.events: list[SafetyEvent] = []
        self._mode = _OFF
        self._low = 0
        self._fade_step = 0.0
        self._resumable = False
        self._t = 0.0
        self._out = (0.0, 0.0, 0.0)

    @property
    def output(self) -> tuple[float, float, float]:
        """The last force returned."""
        return self._out

    @property
    def engaged(self) -> bool:
        """Whether force passes (engaged, possibly ramping or capped); False while off or fading."""
        return self._mode == _ON

    @property
    def fading(self) -> bool:
        """Whether a stall fade is in progress."""
        return self._mode == _FADE

    def _magnitude(self) -> float:
        ox, oy, oz = self._out
        return math.sqrt(ox * ox + oy * oy + oz * oz)

    def _event(self, kind: str, detail: str, before_n: float) -> None:
        self.events.append((self._t, kind, detail, before_n, self._magnitude()))

    # -- trips -----------------------------------------------------------------------------------
    def fault(self, reason: str, kind: str = "fault", t_s: float | None = None) -> tuple[float, float, float]:
        """A fault: zero at once (write it); force returns only by the engage rule."""
        if t_s is not None:
            self._t = float(t_s)
        before = self._magnitude()
        self._mode = _OFF
        self.scale = 0.0
        self.cap_n = math.inf
        self._low = 0
        self._resumable = False
        self.trips += 1
        self.last_trip = reason
        self._out = (0.0, 0.0, 0.0)
        self._event(kind, reason, before)
        return self._out

    def trip(self, reason: str) -> tuple[float, float, float]:
        """Same as :meth:`fault` (kind ``fault``)."""
        return self.fault(reason)

    def stall(self, reason: str, lateness_s: float, zeroed: bool = False, kind: str = "watchdog",
              t_s: float | None = None) -> tuple[float, float, float]:
        """A stall of ``lateness_s`` seconds: start (or continue) the fade; returns this tick's force.

        ``zeroed``: the device was already commanded zero (by the independent deadline), so the
        force is zero at once and the fade is skipped.  A stall longer than
        ``params.resume_max_stall_s`` is treated the same way: zero at once, then the engage rule.
        """
        if t_s is not None:
            self._t = float(t_s)
        before = self._magnitude()
        brief = lateness_s <= self.params.resume_max_stall_s
        if not brief:  # the hand may have moved and the firmware's keep-alive may have cut already:
            zeroed = True  # no fade from a stale force, zero at once (and no resume)
        if self._mode == _FADE:
            self._resumable = self._resumable and brief
        else:
            self._resumable = self._mode == _ON and brief
            if self._resumable:
                self.cap_n = min(self.cap_n, before)
            fade_s = self.params.stall_fade_s
            self._fade_step = before * self.period_s / fade_s * (1.0 + 1e-9) if fade_s > 0 else math.inf
        self.trips += 1
        self.last_trip = reason
        self._mode = _FADE
        self.scale = 0.0
        self._low = 0
        if zeroed:
            self._out = (0.0, 0.0, 0.0)
            self._event(kind, reason, before)
            self._end_fade()
        else:
            self._fade()
            self._event(kind, reason, before)
        return self._out

    def _fade(self) -> None:
        magnitude = self._magnitude()
        left = magnitude - self._fade_step
        if left <= 0.0:
            self._out = (0.0, 0.0, 0.0)
            self._end_fade()
        else:
            f = left / magnitude
            ox, oy, oz = self._out
            self._out = (ox * f, oy * f, oz * f)

    def _end_fade(self) -> None:
        if self._resumable:
            self._mode = _ON
            self.scale = 0.0
            self._ramp_step = self._resume_ramp
            self._event("resumed", f"ramping back in, capped at {self.cap_n:.3f} N", 0.0)
        else:
            self._mode = _OFF
            self.cap_n = math.inf
        self._resumable = False

    # -- the filter -----------------------------------------------------------------------------
    def filter(self, fx: float, fy: float, fz: float, t_s: float | None = None) -> tuple[float, float, float]:
        """The force to write for a requested force (newtons, device frame) at time ``t_s``."""
        if t_s is not None:
            self._t = t_s
        if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
            return self.fault("non-finite force requested", "nan")
        mode = self._mode
        if mode == _FADE:
            self._fade()
            return self._out
        p = self.params
        magnitude = math.sqrt(fx * fx + fy * fy + fz * fz)
        if mode == _OFF:
            self._low = self._low + 1 if magnitude < p.engage_below_n else 0
            if self._low < p.engage_ticks:
                return self._out  # zero
            self._mode = _ON
            self.scale = 0.0
            self._ramp_step = self._engage_ramp
            self._event("engaged", f"request below {p.engage_below_n:g} N for {p.engage_ticks} ticks", 0.0)
        if self.scale < 1.0:
            self.scale = min(1.0, self.scale + self._ramp_step)
            fx, fy, fz = fx * self.scale, fy * self.scale, fz * self.scale
            magnitude *= self.scale
        limit = self.max_force_n
        cap = self.cap_n
        if cap < limit:
            if self.scale >= 1.0 and magnitude <= max(cap, p.engage_below_n):
                self.cap_n = math.inf
                self._event("cap_lifted", f"request {magnitude:.3f} N back within the cap {cap:.3f} N",
                            self._magnitude())
            else:
                limit = cap
        if magnitude > limit:
            f = limit / magnitude
            fx, fy, fz = fx * f, fy * f, fz * f
        ox, oy, oz = self._out
        dx, dy, dz = fx - ox, fy - oy, fz - oz
        step = math.sqrt(dx * dx + dy * dy + dz * dz)
        if step > self.max_step_n:
            f = self.max_step_n / step
            fx, fy, fz = ox + dx * f, oy + dy * f, oz + dz * f
        self._out = (fx, fy, fz)
        return self._out


def _ramp_step(ramp_s: float, period_s: float) -> float:
    return 1.0 if ramp_s <= 0 else period_s / ramp_s


def event_fields(events: list[SafetyEvent]) -> dict[str, float]:
    """The live-state fields (:data:`palpation.shared_state.LIVE_STATE`) of the last event."""
    if not events:
        return {"safety_events": 0.0, "event_kind": 0.0}
    t, kind, _detail, before, after = events[-1]
    return {"safety_events": float(len(events)), "event_kind": float(EVENT_KINDS.index(kind) + 1),
            "event_t_s": float(t), "event_before_n": float(before), "event_after_n": float(after)}


def event_summary(fields: dict[str, Any]) -> str | None:
    """One HUD line for the live-state fields of :func:`event_fields` (``None``: no event yet)."""
    code = int(fields.get("event_kind", 0.0))
    if not 1 <= code <= len(EVENT_KINDS):
        return None
    return (f"safety: {EVENT_KINDS[code - 1]} at {float(fields.get('event_t_s', 0.0)):.3f} s, "
            f"|F| {float(fields.get('event_before_n', 0.0)):.2f} -> {float(fields.get('event_after_n', 0.0)):.2f} N"
            f"   ({int(fields.get('safety_events', 0.0))} event(s))")


def event_dicts(events: Iterable[SafetyEvent]) -> list[dict[str, Any]]:
    """Safety events as JSON-ready dicts (``t_s``, ``kind``, ``detail``, ``force_before_n``, ``force_after_n``)."""
    return [{"t_s": float(t), "kind": kind, "detail": detail, "force_before_n": float(before),
             "force_after_n": float(after)} for t, kind, detail, before, after in events]
