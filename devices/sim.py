"""A simulated stylus: device dynamics, a hand that holds it, and scripted strokes.

The device knows nothing of skin or rendering (``devices`` never imports ``palpation``): it
integrates the forces it is given and a scripted hand moves it.  Each ``write_force`` holds
the commanded force for one servo period (zero-order hold, as a real device's amplifier does)
and advances the simulation by that period, so a simulated run is exactly as long as its
number of ticks, whatever the wall clock does.  Everything is deterministic from ``seed``.

Model (device frame, SI)
------------------------
* **Mechanism**: a point mass ``mass_kg`` with viscous damping ``physical_damping`` (from the
  profile: it is what makes a sampled wall passive) and Coulomb friction ``friction_n``
  (smoothed below 1 mm/s), integrated with semi-implicit Euler in ``substeps`` per period.
* **Hand**: laterally a spring-damper (``hand_stiffness``, ``hand_damping``) pulling the
  stylus toward the scripted target; vertically the same spring, but its force is limited to
  ``[-force_n, +lift_force_n]``, so when the target lies below the surface the hand presses
  with ``force_n`` newtons -- a force-controlled press, as people do.  Hand damping acts
  on the absolute vertical velocity (the arm's own damping).  A physiological tremor (three
  sinusoids of 8-12 Hz, ``tremor_m`` amplitude, phases from ``seed``) is added to the target.
* **Encoder and link** (from the device profile, ``profile=NAME``): positions are quantised
  to the profile's ``encoder_resolution_m`` and reported ``latency_s`` late (rounded to
  whole periods: sensing plus the USB round trip); the mechanism's damping is the profile's
  ``physical_damping_n_s_per_m``, a *lower bound* of the real device's, so a simulated
  contact is never kinder than the hardware.  Like a raw-encoder device (the Falcon), the
  stylus reports no velocity (the servo loop estimates it, :mod:`palpation.velocity`);
  ``report_velocity=1`` gives the driver-style finite difference of quantised positions
  through a first-order low-pass (``velocity_cutoff_hz``) instead.

Strokes (:class:`Stroke`)
-------------------------
Every stroke is a closed cycle: *approach* (hover above the start point, then the target
descends to ``press_z_m``), *work* (the target moves along the path at ``speed_m_s``),
*lift-off* (the target rises back to the hover height and waits there).

* ``raster``: ``lines`` parallel lines along x over ``region_m`` (boustrophedon, staying
  in contact between lines);
* ``line``: one line along x through the region's centre;
* ``press``: press at the region's centre, hold ``hold_s``, release.

URIs: ``sim:raster``, ``sim:line``, ``sim:press``, optionally with parameters as a query,
e.g. ``sim:press?force_n=2&hold_s=1.5`` (keywords of :func:`open_sim`).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass
from dataclasses import fields as dataclass_fields

import numpy as np

from devices.base import DeviceDisconnected, DeviceInfo, DeviceState, HapticDevice, load_profile

__all__ = ["Stroke", "SimulatedStylus", "HandParams", "open_sim", "STROKES", "STROKE_OVERHEAD_S"]

STROKES = ("raster", "line", "press")


@dataclass(frozen=True)
class Stroke:
    """A scripted stroke in the device frame (see the module docstring).

    Parameters
    ----------
    kind : "raster" | "line" | "press"
    region_m : (x0, y0, x1, y1)
        Box the path covers, device frame, metres.
    contact_z_m : float
        Highest surface point along the path (the hand hovers ``hover_m`` above it).
    press_z_m : float
        Where the hand's vertical target goes during the work phase; must lie below the lowest
        surface point by more than ``force_n / hand_stiffness`` so that the press saturates.
    speed_m_s : float
        Speed of the target along the path, device frame.
    lines : int
        Raster lines.
    hold_s : float
        Press: how long the press is held.
    work_s : float or None
        Cap on the work phase's duration (the stroke lifts off where it is when it runs out).
    approach_s, lift_s, hover_s : float
        Durations of the descent, the rise and the still hover before the descent and after
        the rise.
    """

    kind: str = "raster"
    region_m: tuple[float, float, float, float] = (-0.02, -0.02, 0.02, 0.02)
    contact_z_m: float = 0.0
    press_z_m: float = -0.01
    speed_m_s: float = 0.04
    lines: int = 5
    hold_s: float = 1.0
    work_s: float | None = None
    hover_m: float = 0.004
    approach_s: float = 0.6
    lift_s: float = 0.4
    hover_s: float = 0.3

    def __post_init__(self) -> None:
        if self.kind not in STROKES:
            raise ValueError(f"stroke must be one of {', '.join(STROKES)}, got {self.kind!r}")
        x0, y0, x1, y1 = (float(v) for v in self.region_m)
        if not (x1 > x0 and y1 >= y0):
            raise ValueError(f"stroke region_m must be (x0, y0, x1, y1) with x1 > x0, y1 >= y0, got {self.region_m!r}")
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s > 0):
            raise ValueError(f"stroke speed must be positive, got {self.speed_m_s!r} m/s")
        if not (isinstance(self.lines, int) and self.lines >= 1):
            raise ValueError(f"stroke lines must be an integer >= 1, got {self.lines!r}")
        if not self.press_z_m < self.contact_z_m:
            raise ValueError(f"stroke press_z_m ({self.press_z_m}) must lie below contact_z_m ({self.contact_z_m})")
        for name in ("hold_s", "approach_s", "lift_s", "hover_s", "hover_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"stroke {name} must be positive, got {value!r}")
        if self.work_s is not None and not (math.isfinite(self.work_s) and self.work_s > 0):
            raise ValueError(f"stroke work_s must be positive, got {self.work_s!r}")

    def path_xy(self) -> list[tuple[float, float]]:
        """Waypoints of the work phase (device frame, metres)."""
        x0, y0, x1, y1 = self.region_m
        if self.kind == "press":
            return [((x0 + x1) / 2, (y0 + y1) / 2)]
        if self.kind == "line":
            yc = (y0 + y1) / 2
            return [(x0, yc), (x1, yc)]
        points = []
        ys = [y0] if self.lines == 1 else [y0 + (y1 - y0) * k / (self.lines - 1) for k in range(self.lines)]
        for k, y in enumerate(ys):
            xs = (x0, x1) if k % 2 == 0 else (x1, x0)
            points += [(xs[0], y), (xs[1], y)]
        return points

    def schedule(self) -> "_Schedule":
        """Target trajectory as piecewise-linear segments (times in seconds from the start)."""
        hover_z = self.contact_z_m + self.hover_m
        path = self.path_xy()
        knots: list[tuple[float, float, float, float]] = []  # (t, x, y, z)
        t = 0.0
        x, y = path[0]
        knots.append((t, x, y, hover_z))
        t += self.hover_s
        knots.append((t, x, y, hover_z))
        t += self.approach_s
        knots.append((t, x, y, self.press_z_m))
        work_start = t
        if self.kind == "press":
            t += self.hold_s
            knots.append((t, x, y, self.press_z_m))
        else:
            budget = math.inf if self.work_s is None else self.work_s
            for nx, ny in path[1:]:
                seg = math.hypot(nx - x, ny - y) / self.speed_m_s
                if t + seg - work_start > budget:
                    f = (budget - (t - work_start)) / seg
                    x, y = x + (nx - x) * f, y + (ny - y) * f
                    t = work_start + budget
                    knots.append((t, x, y, self.press_z_m))
                    break
                t += seg
                x, y = nx, ny
                knots.append((t, x, y, self.press_z_m))
        work_end = t
        t += self.lift_s
        knots.append((t, x, y, hover_z))
        t += self.hover_s
        knots.append((t, x, y, hover_z))
        return _Schedule(knots, work_start, work_end)


#: Duration of a default stroke outside its work phase (hover, approach, lift-off, hover), s.
STROKE_OVERHEAD_S = 2 * Stroke.hover_s + Stroke.approach_s + Stroke.lift_s


class _Schedule:
    """Piecewise-linear target with a moving segment pointer (cheap per tick)."""

    def __init__(self, knots: list[tuple[float, float, float, float]], work_start_s: float, work_end_s: float):
        self.knots = knots
        self.duration_s = knots[-1][0]
        self.work_start_s = work_start_s
        self.work_end_s = work_end_s
        self._k = 0

    def at(self, t: float) -> tuple[float, float, float, float, float, float]:
        """Target (x, y, z) and its velocity at time ``t``."""
        knots = self.knots
        k = self._k
        if t < knots[k][0]:
            k = 0
        while k < len(knots) - 2 and t >= knots[k + 1][0]:
            k += 1
        self._k = k
        t0, x0, y0, z0 = knots[k]
        t1, x1, y1, z1 = knots[k + 1]
        span = t1 - t0
        if span <= 0.0 or t >= t1:
            return x1, y1, z1, 0.0, 0.0, 0.0
        f = (t - t0) / span if t > t0 else 0.0
        vx, vy, vz = (x1 - x0) / span, (y1 - y0) / span, (z1 - z0) / span
        return x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, z0 + (z1 - z0) * f, vx, vy, vz


@dataclass(frozen=True)
class HandParams:
    """The simulated hand and mechanism (see the module docstring); SI units."""

    mass_kg: float = 0.1
    friction_n: float = 0.04
    hand_stiffness_n_per_m: float = 800.0
    hand_damping_n_s_per_m: float = 12.0
    force_n: float = 1.0
    lift_force_n: float = 2.0
    tremor_m: float = 15e-6
    velocity_cutoff_hz: float = 150.0
    substeps: int = 4

    def __post_init__(self) -> None:
        for name in ("mass_kg", "hand_stiffness_n_per_m", "force_n", "lift_force_n", "velocity_cutoff_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"simulated hand {name} must be positive, got {value!r}")
        for name in ("friction_n", "hand_damping_n_s_per_m", "tremor_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"simulated hand {name} must be >= 0, got {value!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"simulated hand substeps must be an integer >= 1, got {self.substeps!r}")


_F64 = np.dtype(np.float64)  # write_force's fast path: the servo's native float64 (3,) array
_new_state = object.__new__  # DeviceState without its generated __init__ (read(), once per tick)
#: DeviceState's fields that have defaults, and the defaults (read() starts from them).
_STATE_DEFAULTS = {f.name: f.default for f in dataclass_fields(DeviceState) if f.default is not MISSING}

#: Ticks per block of precomputed tremor offsets (:meth:`SimulatedStylus._tremor_rows`): 1 s.
_TREMOR_BLOCK = 1000


class SimulatedStylus(HapticDevice):
    """A stylus in a simulated hand following a :class:`Stroke` (see the module docstring).

    Attributes of interest to tests and tools: ``t_s`` (simulation time), ``last_force_n``
    (the force currently held), ``finished`` (the stroke's cycle is complete),
    ``schedule`` (the target trajectory), ``true_position_m`` (unquantised).
    """

    def __init__(self, stroke: Stroke | None = None, hand: HandParams | None = None,
                 info: DeviceInfo | None = None, seed: int = 0, report_velocity: bool = False):
        self.stroke = stroke or Stroke()
        self.report_velocity = bool(report_velocity)
        self.hand = hand or HandParams()
        self._info = info or load_profile("sim")
        self.seed = int(seed)
        self.schedule = self.stroke.schedule()
        rng = np.random.default_rng(self.seed)
        # Tremor: per axis three sinusoids, 8-12 Hz, random phases; total amplitude tremor_m.
        self._tremor = [
            [(float(rng.uniform(8.0, 12.0)) * 2 * math.pi, float(rng.uniform(0, 2 * math.pi))) for _ in range(3)]
            for _ in range(3)
        ]
        self._is_open = False
        self._reset()

    @property
    def info(self) -> DeviceInfo:
        return self._info

    @property
    def period_s(self) -> float:
        """Simulation step per ``write_force`` (the profile's nominal period)."""
        return self._info.period_s

    @property
    def finished(self) -> bool:
        """Whether the stroke (approach, work, lift-off, hover) is over."""
        return self.t_s >= self._end_s

    @property
    def last_force_n(self) -> np.ndarray:
        """The force currently held (3,), newtons (made when asked, not every tick)."""
        return np.array(self._f)

    @property
    def true_position_m(self) -> np.ndarray:
        """Exact (unquantised) stylus position, metres."""
        return np.array(self._x)

    def _reset(self) -> None:
        tx, ty, tz, *_ = self.schedule.at(0.0)
        self._end_s = self.schedule.duration_s - 1e-9  # ``finished`` from here (asked every tick)
        self.t_s = 0.0
        self._ticks = 0
        self._x = [tx, ty, tz]
        self._v = [0.0, 0.0, 0.0]
        self._f = (0.0, 0.0, 0.0)
        self._qx = [0.0, 0.0, 0.0]
        self._quantise_into(self._x, self._qx)
        self._vel_est = [0.0, 0.0, 0.0]
        # Latency: a ring of the last ``delay`` quantised positions, flat floats.
        delay = int(round(self._info.latency_s / self._info.period_s))
        self._delay = delay
        self._ring = self._qx * max(delay, 1)
        self._ring_k = 0
        self._out = list(self._qx)
        # _advance's constants, unpacked once per stroke rather than once per tick (the hand and
        # the profile are immutable): substeps, mass, mechanism damping, friction, hand spring
        # and damper, press and lift limits, tremor on/off
        hp = self.hand
        self._constants = (hp.substeps, hp.mass_kg, self._info.physical_damping_n_s_per_m, hp.friction_n,
                           hp.hand_stiffness_n_per_m, hp.hand_damping_n_s_per_m, -hp.force_n, hp.lift_force_n,
                           hp.tremor_m > 0)
        # the tremor's offsets per substep, computed for a block of ticks at a time (_tremor_rows)
        self._tremor_block: list[list[float]] = []
        self._tremor_first, self._tremor_dt = 0, 0.0

    def _tremor_rows(self, starts_s: np.ndarray, dt: float, n: int) -> list[list[float]]:
        """The tremor (x, y, z offsets, m) at every substep of ticks starting at ``starts_s`` (s).

        Row ``i`` holds ``3 n`` floats: substep ``j``'s offsets at ``3 j``.  The substep times
        are those :meth:`_advance` steps through (``t``, ``t + h``, ``(t + h) + h``, ... with
        ``h = dt / n``) and each axis' offset is ``(sin(w1 t + p1) + sin(w2 t + p2) +
        sin(w3 t + p3)) * tremor_m / 3`` in that order, so the values are the per-substep
        ones bit for bit (NumPy's float64 sine agrees with ``math.sin``; the simulation tests'
        trace digests check it), for a fraction of the per-tick cost of 9 ``n`` sines."""
        h = dt / n
        times = np.empty((starts_s.size, n))
        current = np.asarray(starts_s, np.float64)
        for j in range(n):
            times[:, j] = current
            current = current + h
        amp = self.hand.tremor_m / 3.0
        out = np.empty((starts_s.size, n, 3))
        for axis, ((w1, p1), (w2, p2), (w3, p3)) in enumerate(self._tremor):
            out[:, :, axis] = (np.sin(w1 * times + p1) + np.sin(w2 * times + p2) + np.sin(w3 * times + p3)) * amp
        return out.reshape(starts_s.size, 3 * n).tolist()

    def _quantise_into(self, x: list[float], out: list[float]) -> None:
        res = self._info.encoder_resolution_m
        if res <= 0:
            out[0], out[1], out[2] = x[0], x[1], x[2]
        else:
            out[0], out[1], out[2] = round(x[0] / res) * res, round(x[1] / res) * res, round(x[2] / res) * res

    def open(self) -> None:
        """Start at the stroke's beginning with zero force (re-opening restarts the stroke)."""
        if not self._is_open:
            self.schedule = self.stroke.schedule()
            self._reset()
            self._is_open = True

    def close(self) -> None:
        """Zero the force and close; idempotent."""
        self._f = (0.0, 0.0, 0.0)
        self._is_open = False

    def _check_open(self) -> None:
        if not self._is_open:
            raise DeviceDisconnected(f"{self._info.name}: device is not open")

    def read(self) -> DeviceState:
        """The quantised position ``latency_s`` ago (and, with ``report_velocity``, the
        driver-style velocity estimate) at ``t_s``."""
        if not self._is_open:
            self._check_open()
        # the frozen dataclass's generated __init__ (four object.__setattr__ calls) costs more
        # than the rest of read(); its fields are filled directly, the same object results
        state = _new_state(DeviceState)
        fields = state.__dict__
        fields.update(_STATE_DEFAULTS)  # every field with a default (buttons, ...), then the reading
        fields["t_s"] = self.t_s
        fields["position_m"] = np.array(self._out)
        fields["velocity_m_s"] = np.array(self._vel_est) if self.report_velocity else None
        return state

    def zero(self) -> None:
        """Command zero force without advancing the simulation (an extra zero on exit or after
        a fault is not a tick of the stroke)."""
        self._f = (0.0, 0.0, 0.0)

    def write_force(self, force_n: np.ndarray) -> None:
        """Hold ``force_n`` (3,) for one period and advance the simulation by it.

        A non-finite force is refused (``ValueError``) and the held force becomes zero.
        """
        if not self._is_open:
            self._check_open()
        if type(force_n) is np.ndarray and force_n.dtype is _F64 and force_n.ndim == 1 and force_n.size == 3:
            fx, fy, fz = force_n.tolist()  # the servo loop's case: no conversion, no copy
        else:
            fx, fy, fz = np.asarray(force_n, dtype=np.float64).reshape(3).tolist()
        if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
            self._f = (0.0, 0.0, 0.0)
            raise ValueError(f"{self._info.name}: refusing a non-finite force {(fx, fy, fz)!r}")
        self._f = (fx, fy, fz)
        self._advance(self._info.period_s)

    def _advance(self, dt: float) -> None:
        """``hand.substeps`` semi-implicit Euler steps of the stylus (module docstring), in plain
        floats: the hand's spring-damper towards the tremulous target, the held force, the
        mechanism's damping and smoothed Coulomb friction (per tick a few µs, no containers)."""
        hp = self.hand
        n, m, b, fc, k, bh, press, lift, tremor = self._constants
        h = dt / n
        schedule = self.schedule
        knots, seg, last = schedule.knots, schedule._k, len(schedule.knots) - 2
        t0, tx0, ty0, tz0 = knots[seg]
        t1, tx1, ty1, tz1 = knots[seg + 1]
        # the segment's span, steps and target velocity: _Schedule.at's arithmetic, once per segment
        span = t1 - t0
        ex, ey, ez = tx1 - tx0, ty1 - ty0, tz1 - tz0
        tvx_seg, tvy_seg = (ex / span, ey / span) if span > 0.0 else (0.0, 0.0)
        sqrt = math.sqrt
        if tremor:  # the tremor's offsets of this tick's substeps, precomputed per block of ticks
            ticks = self._ticks
            i = ticks - self._tremor_first
            block = self._tremor_block
            if not (0 <= i < len(block)) or self._tremor_dt != dt or self.t_s != ticks * dt:
                i = 0
                if self.t_s == ticks * dt:
                    block = self._tremor_rows(np.arange(ticks, ticks + _TREMOR_BLOCK) * dt, dt, n)
                    self._tremor_block, self._tremor_first, self._tremor_dt = block, ticks, dt
                else:  # a tick of another period: this tick's row on its own
                    block = self._tremor_rows(np.array([self.t_s]), dt, n)
            trem = block[i]
        x, v = self._x, self._v
        x0, x1, x2 = x
        v0, v1, v2 = v
        fx, fy, fz = self._f
        t = self.t_s
        j = 0
        for _ in range(n):
            # the hand: a spring-damper towards the target plus tremor; vertically a press
            # of at most force_n (a force-controlled hand), lifting with at most lift_force_n.
            # The target: _Schedule.at inlined (the same arithmetic; the segment changes rarely).
            if t < t0 or (seg < last and t >= t1):
                schedule._k = seg
                tx, ty, tz, tvx, tvy, _ = schedule.at(t)
                seg = schedule._k
                t0, tx0, ty0, tz0 = knots[seg]
                t1, tx1, ty1, tz1 = knots[seg + 1]
                span = t1 - t0
                ex, ey, ez = tx1 - tx0, ty1 - ty0, tz1 - tz0
                tvx_seg, tvy_seg = (ex / span, ey / span) if span > 0.0 else (0.0, 0.0)
            elif span <= 0.0 or t >= t1:
                tx, ty, tz, tvx, tvy = tx1, ty1, tz1, 0.0, 0.0
            else:
                f = (t - t0) / span if t > t0 else 0.0
                tx, ty, tz, tvx, tvy = tx0 + ex * f, ty0 + ey * f, tz0 + ez * f, tvx_seg, tvy_seg
            if tremor:
                tx += trem[j]
                ty += trem[j + 1]
                tz += trem[j + 2]
                j += 3
            hx = k * (tx - x0) + bh * (tvx - v0)
            hy = k * (ty - x1) + bh * (tvy - v1)
            hz = k * (tz - x2)
            if hz < press:
                hz = press
            elif hz > lift:
                hz = lift
            hz -= bh * v2
            speed = sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            bf = b + fc / sqrt(speed * speed + 1e-6)  # mechanism damping + Coulomb, smoothed below 1 mm/s
            v0 += (fx + hx - bf * v0) / m * h
            v1 += (fy + hy - bf * v1) / m * h
            v2 += (fz + hz - bf * v2) / m * h
            x0 += v0 * h
            x1 += v1 * h
            x2 += v2 * h
            t += h
        schedule._k = seg
        x[0], x[1], x[2] = x0, x1, x2
        v[0], v[1], v[2] = v0, v1, v2
        self._ticks += 1
        self.t_s = self._ticks * dt  # no drift from summing substeps
        q = self._qx
        q0, q1, q2 = q
        res = self._info.encoder_resolution_m  # _quantise_into, inlined
        if res > 0:
            n0, n1, n2 = round(x0 / res) * res, round(x1 / res) * res, round(x2 / res) * res
        else:
            n0, n1, n2 = x0, x1, x2
        q[0], q[1], q[2] = n0, n1, n2
        if self.report_velocity:
            alpha = 1.0 - math.exp(-2 * math.pi * hp.velocity_cutoff_hz * dt)
            ve = self._vel_est
            ve[0] += alpha * ((n0 - q0) / dt - ve[0])
            ve[1] += alpha * ((n1 - q1) / dt - ve[1])
            ve[2] += alpha * ((n2 - q2) / dt - ve[2])
        out = self._out
        delay = self._delay
        if delay > 0:  # the reported position is the one ``delay`` ticks old
            ring, rk = self._ring, self._ring_k
            k = 3 * rk
            out[0], out[1], out[2] = ring[k], ring[k + 1], ring[k + 2]
            ring[k], ring[k + 1], ring[k + 2] = n0, n1, n2
            self._ring_k = (rk + 1) % delay
        else:
            out[0], out[1], out[2] = n0, n1, n2


def _parse_query(rest: str) -> tuple[str, dict[str, float | int | str]]:
    kind, _, query = rest.partition("?")
    options: dict[str, float | int | str] = {}
    if query:
        for item in query.split("&"):
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise ValueError(f"sim URI parameter {item!r} must look like key=value")
            if key == "profile":  # a device-profile name, the one text option
                options[key] = value
                continue
            try:
                options[key] = int(value) if key in ("lines", "seed", "report_velocity") else float(value)
            except ValueError:
                raise ValueError(f"sim URI parameter {key}={value!r} is not a number") from None
    return kind, options


_STROKE_KEYS = {"region_m", "contact_z_m", "press_z_m", "speed_m_s", "lines", "hold_s", "work_s",
                "hover_m", "approach_s", "lift_s", "hover_s"}
_HAND_KEYS = set(HandParams.__dataclass_fields__)


def open_sim(rest: str, **options) -> SimulatedStylus:
    """Opener of ``sim:<stroke>[?key=value&...]`` for :func:`devices.registry.open_device`.

    Keywords (also accepted in the query): the fields of :class:`Stroke` (``speed_m_s``,
    ``lines``, ``hold_s``, ``work_s``, ``region_m``, ``contact_z_m``, ``press_z_m``, ...), of
    :class:`HandParams` (``force_n``, ``tremor_m``, ...), ``seed``, ``profile`` (a profile
    name, default ``"sim"``: its encoder, latency and damping are the stylus's) and
    ``report_velocity`` (0/1, default 0).  Without a region the stroke covers the central 40 % of the
    workspace at the workspace centre's height.
    """
    kind, query = _parse_query(rest or "raster")
    merged: dict = {**query, **options}
    unknown = set(merged) - _STROKE_KEYS - _HAND_KEYS - {"seed", "profile", "report_velocity"}
    if unknown:
        raise ValueError(f"unknown sim option(s) {', '.join(sorted(unknown))} in sim:{rest}")
    info = load_profile(str(merged.pop("profile", "sim")))
    seed = int(merged.pop("seed", 0))
    report_velocity = bool(int(merged.pop("report_velocity", 0)))
    hand = HandParams(**{k: merged.pop(k) for k in list(merged) if k in _HAND_KEYS})
    lo, hi = np.asarray(info.workspace_min_m), np.asarray(info.workspace_max_m)
    centre, half = (lo + hi) / 2, (hi - lo) * 0.2
    merged.setdefault("region_m", (centre[0] - half[0], centre[1] - half[1], centre[0] + half[0], centre[1] + half[1]))
    merged.setdefault("contact_z_m", float(centre[2]))
    merged.setdefault("press_z_m", merged["contact_z_m"] - 2.0 * hand.force_n / hand.hand_stiffness_n_per_m - 0.002)
    if "lines" in merged:
        merged["lines"] = int(merged["lines"])
    stroke = Stroke(kind=kind, **merged)
    return SimulatedStylus(stroke, hand, info, seed, report_velocity)
