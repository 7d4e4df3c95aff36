"""Reject position samples a mechanism cannot produce (encoder glitches, corrupted frames).

A hand moves a stylus at a few tenths of a metre per second and peaks near 1-2 m/s in fast
strokes; a sample that moved further than ``max_speed_m_s * dt + slack_m`` since the last
accepted one, or that lies far outside the device's workspace box, is not a motion but a fault
(a missed encoder count burst, a bit flip in an unchecked frame).  :class:`PositionGuard`
rejects it with :class:`EncoderGlitch`; the driver zeroes the force before raising.

A real step of the encoder count (the arm moved while nobody read it, an index pulse
re-homing) would otherwise be rejected for ever: after ``reanchor_after`` consecutive rejected
samples that agree with *each other* within the bound, the guard accepts the new position.
"""

from __future__ import annotations

import math

import numpy as np

from devices.base import ProtocolError

__all__ = ["EncoderGlitch", "PositionGuard"]


class EncoderGlitch(ProtocolError):
    """A position sample jumped beyond the physical bound; it was rejected and the force zeroed."""


class PositionGuard:
    """Physical plausibility check of successive positions.

    Parameters
    ----------
    workspace_min_m, workspace_max_m : (3,) metres
        The device's workspace box; samples beyond it by more than ``margin_m`` are rejected.
    max_speed_m_s : float
        Fastest plausible stylus speed, m/s (default 2.0).
    slack_m : float
        Allowance on top of ``max_speed_m_s * dt`` for quantisation and clock jitter, metres
        (default 5 mm).
    margin_m : float or None
        How far outside the workspace box a sample may lie; default a quarter of the box's
        largest side, at least 20 mm.
    reanchor_after : int
        Consecutive mutually consistent rejected samples after which the new position is
        accepted (default 3).
    """

    def __init__(self, workspace_min_m, workspace_max_m, max_speed_m_s: float = 2.0,
                 slack_m: float = 0.005, margin_m: float | None = None,
                 reanchor_after: int = 3) -> None:
        lo = np.asarray(workspace_min_m, dtype=np.float64).reshape(3)
        hi = np.asarray(workspace_max_m, dtype=np.float64).reshape(3)
        if not (math.isfinite(max_speed_m_s) and max_speed_m_s > 0):
            raise ValueError(f"max_speed_m_s must be positive, got {max_speed_m_s!r}")
        if not (math.isfinite(slack_m) and slack_m >= 0):
            raise ValueError(f"slack_m must be non-negative, got {slack_m!r}")
        if reanchor_after < 1:
            raise ValueError(f"reanchor_after must be at least 1, got {reanchor_after!r}")
        if margin_m is None:
            margin_m = max(0.02, 0.25 * float(np.max(hi - lo)))
        self.lo = lo - margin_m
        self.hi = hi + margin_m
        self.max_speed_m_s = float(max_speed_m_s)
        self.slack_m = float(slack_m)
        self.reanchor_after = int(reanchor_after)
        self.rejected = 0
        self.reset()

    def reset(self) -> None:
        """Forget the last accepted sample (after a reconnect)."""
        self._last_p: np.ndarray | None = None
        self._last_t = 0.0
        self._cand_p: np.ndarray | None = None
        self._cand_t = 0.0
        self._cand_count = 0

    def bound_m(self, dt_s: float) -> float:
        """Largest plausible displacement over ``dt_s`` seconds, metres."""
        return self.max_speed_m_s * max(dt_s, 0.0) + self.slack_m

    def check(self, position_m: np.ndarray, t_s: float) -> None:
        """Accept ``position_m`` at time ``t_s`` or raise :class:`EncoderGlitch`."""
        p = np.asarray(position_m, dtype=np.float64)
        if not np.all(np.isfinite(p)):
            self._reject(p, t_s)
            raise EncoderGlitch(f"non-finite position {p.tolist()} rejected")
        if np.any(p < self.lo) or np.any(p > self.hi):
            self._reject(p, t_s)
            raise EncoderGlitch(
                f"position {np.round(p * 1e3, 1).tolist()} mm lies outside the workspace "
                f"{np.round(self.lo * 1e3, 1).tolist()}..{np.round(self.hi * 1e3, 1).tolist()} mm; "
                "sample rejected")
        if self._last_p is None:
            self._accept(p, t_s)
            return
        dt = t_s - self._last_t
        jump = float(np.linalg.norm(p - self._last_p))
        bound = self.bound_m(dt)
        if jump <= bound:
            self._accept(p, t_s)
            return
        if self._reject(p, t_s):
            self._accept(p, t_s)
            return
        raise EncoderGlitch(
            f"position jumped {jump * 1e3:.1f} mm in {dt * 1e3:.2f} ms, beyond the physical bound "
            f"{bound * 1e3:.1f} mm (max speed {self.max_speed_m_s:g} m/s + {self.slack_m * 1e3:g} mm); "
            "sample rejected")

    def _accept(self, p: np.ndarray, t_s: float) -> None:
        self._last_p, self._last_t = p.copy(), t_s
        self._cand_p, self._cand_count = None, 0

    def _reject(self, p: np.ndarray, t_s: float) -> bool:
        """Count a rejected sample; True when enough consistent ones say it is real."""
        self.rejected += 1
        finite = bool(np.all(np.isfinite(p)) and np.all(p >= self.lo) and np.all(p <= self.hi))
        if not finite:
            self._cand_p, self._cand_count = None, 0
            return False
        if (self._cand_p is not None
                and np.linalg.norm(p - self._cand_p) <= self.bound_m(t_s - self._cand_t)):
            self._cand_count += 1
        else:
            self._cand_count = 1
        self._cand_p, self._cand_t = p.copy(), t_s
        return self._cand_count >= self.reanchor_after
