"""Velocity of the stylus from encoder positions, for devices that report none.

A coarse encoder (the Touch resolves 55 µm, the Falcon about 60 µm) makes the finite
difference of positions a train of spikes: at 1 kHz one count is 55 mm/s.  The servo loop
needs a velocity for the contact damping and the passivity observer, so it estimates one:

* :class:`KalmanVelocity` (the default): a steady-state Kalman filter per axis with a
  constant-velocity model driven by white acceleration (an alpha-beta tracker; gains from
  the tracking index ``lambda = sigma_a T^2 / sigma_x`` (Kalata 1984), ``sigma_x`` the
  quantisation noise ``resolution / sqrt(12)``, ``sigma_a`` the hand's acceleration scale).
  It weighs each count by what the encoder can tell: on a fine encoder it follows the
  finite difference closely, on a coarse one it averages over as many ticks as the
  quantisation needs.  O(1) per tick, plain floats.
* :class:`LowpassVelocity`: the former estimate, the finite difference through a
  first-order low-pass at 150 Hz, kept for comparison.
* :class:`FoawVelocity`: first-order adaptive windowing (Janabi-Sharifi, Hayward & Chen 2000,
  "Discrete-time adaptive windowing for velocity estimation", IEEE TCST 8(6)): the longest
  window whose end-point line passes within one count of every sample in it (both end points
  are quantised too, so half a count, the bound for one sample, fails any window).  O(window^2)
  per tick, so it is measured, not used in the loop.

:func:`velocity_errors` measures the three on a simulated stroke's encoder readings
(``palpate bench-noise --profiles``).
"""

from __future__ import annotations

import math

__all__ = ["KalmanVelocity", "LowpassVelocity", "FoawVelocity", "make_velocity_estimator", "velocity_errors",
           "DEFAULT_ACCELERATION_M_S2"]

#: Acceleration scale of a hand stroking skin (m/s^2, device frame): the process noise.
#: Chosen among 0.25-8 on the tuning surface (``python -m palpation.bench_force_choices``,
#: ``reports/force_choices.md``): lower cuts the buzz the velocity's noise puts into the
#: damping; 0.5 is the tremor and the raster's turns, not lower.
DEFAULT_ACCELERATION_M_S2 = 0.5


class LowpassVelocity:
    """Finite difference of positions through a first-order low-pass of ``cutoff_hz``."""

    def __init__(self, period_s: float, cutoff_hz: float = 150.0):
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period_s)
        self.inv_period = 1.0 / period_s
        self.last: tuple[float, float, float] | None = None
        self.v = [0.0, 0.0, 0.0]

    def update(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """Next position (m) -> velocity estimate (m/s)."""
        if self.last is not None:
            a, inv = self.alpha, self.inv_period
            lx, ly, lz = self.last
            v = self.v
            v[0] += a * ((x - lx) * inv - v[0])
            v[1] += a * ((y - ly) * inv - v[1])
            v[2] += a * ((z - lz) * inv - v[2])
        self.last = (x, y, z)
        return self.v[0], self.v[1], self.v[2]


def alpha_beta_gains(period_s: float, position_std_m: float, acceleration_m_s2: float) -> tuple[float, float]:
    """Steady-state Kalman gains (alpha, beta) of the constant-velocity model (Kalata 1984)."""
    lam = acceleration_m_s2 * period_s * period_s / max(position_std_m, 1e-12)
    root = math.sqrt(lam * lam + 8.0 * lam)
    alpha = -(lam * lam + 8.0 * lam - (lam + 4.0) * root) / 8.0
    beta = 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(max(1.0 - alpha, 0.0))
    return alpha, beta


class KalmanVelocity:
    """Steady-state Kalman (alpha-beta) velocity per axis (see the module docstring).

    Parameters
    ----------
    period_s : float
        Servo period, s.
    resolution_m : float
        Encoder resolution, metres (device frame); 0 is treated as 1 µm of jitter.
    acceleration_m_s2 : float or None
        Acceleration scale of the motion (process noise), m/s^2; ``None``:
        :data:`DEFAULT_ACCELERATION_M_S2` as it is when the filter is made.
    """

    def __init__(self, period_s: float, resolution_m: float, acceleration_m_s2: float | None = None):
        if acceleration_m_s2 is None:
            acceleration_m_s2 = DEFAULT_ACCELERATION_M_S2
        std = max(resolution_m, 1e-6) / math.sqrt(12.0)
        self.alpha, self.beta = alpha_beta_gains(period_s, std, acceleration_m_s2)
        self.period_s = period_s
        self._b_over_t = self.beta / period_s
        self.started = False
        self.x = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]

    def update(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """Next position (m) -> velocity estimate (m/s)."""
        px, pv = self.x, self.v
        if not self.started:
            px[0], px[1], px[2] = x, y, z
            self.started = True
            return 0.0, 0.0, 0.0
        t, a, bt = self.period_s, self.alpha, self._b_over_t
        # the three axes unrolled (the same arithmetic as a loop over them, without its tuples)
        x0, x1, x2 = px
        v0, v1, v2 = pv
        pred = x0 + v0 * t
        r = x - pred
        px[0] = pred + a * r
        v0 += bt * r
        pred = x1 + v1 * t
        r = y - pred
        px[1] = pred + a * r
        v1 += bt * r
        pred = x2 + v2 * t
        r = z - pred
        px[2] = pred + a * r
        v2 += bt * r
        pv[0], pv[1], pv[2] = v0, v1, v2
        return v0, v1, v2


def make_velocity_estimator(period_s: float, resolution_m: float) -> KalmanVelocity:
    """The servo loop's estimator for a device of ``resolution_m`` (the Kalman filter)."""
    return KalmanVelocity(period_s, resolution_m)


class FoawVelocity:
    """End-fit first-order adaptive windowing (see the module docstring), up to ``max_window`` ticks."""

    def __init__(self, period_s: float, resolution_m: float, max_window: int = 32):
        self.period_s = period_s
        self.d = max(resolution_m, 1e-6)  # one count: the end points are quantised too
        self.max_window = int(max_window)
        self.history: list[tuple[float, float, float]] = []

    def update(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """Next position (m) -> velocity estimate (m/s)."""
        h = self.history
        h.append((x, y, z))
        if len(h) > self.max_window + 1:
            del h[0]
        k = len(h) - 1
        out = [0.0, 0.0, 0.0]
        for axis in range(3):
            best = 0.0
            for n in range(1, k + 1):
                slope = (h[k][axis] - h[k - n][axis]) / n
                if all(abs(h[k - i][axis] - (h[k][axis] - slope * i)) <= self.d for i in range(1, n)):
                    best = slope
                else:
                    break
            out[axis] = best / self.period_s
        return out[0], out[1], out[2]


def velocity_errors(profile: str, speed_m_s: float = 0.04, seed: int = 0) -> dict:
    """RMS velocity error (m/s) of each estimator on a simulated stylus's encoder readings.

    A free-air line stroke of the ``profile``'s simulated stylus (its encoder and latency);
    the truth is the simulation's own velocity (delayed like the readings).
    """
    from devices.sim import open_sim

    device = open_sim("line", profile=profile, speed_m_s=speed_m_s, seed=seed)
    positions, truth = [], []
    delay = device._delay
    with device:
        true_hist: list[float] = []
        while not device.finished:
            state = device.read()
            positions.append(float(state.position_m[0]))
            true_hist.append(device._v[0])
            truth.append(true_hist[max(0, len(true_hist) - 1 - delay)])
            device.write_force((0.0, 0.0, 0.0))
    period, res = device.period_s, device.info.encoder_resolution_m
    start = int(device.schedule.work_start_s / period)
    stop = int(device.schedule.work_end_s / period)
    out = {}
    for name, est in (("lowpass", LowpassVelocity(period)), ("kalman", KalmanVelocity(period, res)),
                      ("foaw", FoawVelocity(period, res))):
        v = [est.update(p, 0.0, 0.0)[0] for p in positions]
        err = [(v[i] - truth[i]) ** 2 for i in range(start, stop)]
        out[name] = math.sqrt(sum(err) / max(len(err), 1))
    return out
