"""Fixtures for the haptic core: a scripted fault-injecting device and simple surfaces."""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np
import pytest

from devices.base import DeviceInfo, DeviceState, DeviceTimeout, HapticDevice
from palpation.surface import Surface

INFO = DeviceInfo("scripted", 3, (-0.05, -0.05, -0.05), (0.05, 0.05, 0.05), max_force_n=3.3,
                  max_stiffness_n_per_m=2000.0, damping_n_s_per_m=5.0, physical_damping_n_s_per_m=1.2)


class ScriptedDevice(HapticDevice):
    """Positions from ``path(tick) -> (x, y, z)``; records every force written.

    Faults: ``read_error_at`` / ``write_error_at`` (tick -> exception instance to raise once),
    ``nan_at`` (ticks whose reading is NaN), ``interrupt_at`` (tick whose read raises
    KeyboardInterrupt), ``sleep_at`` (tick -> seconds to stall in read).
    """

    def __init__(self, path: Callable[[int], tuple[float, float, float]], info: DeviceInfo = INFO,
                 read_error_at: dict | None = None, write_error_at: dict | None = None,
                 nan_at: set | None = None, interrupt_at: int | None = None,
                 sleep_at: dict | None = None, with_velocity: bool = False):
        self.path = path
        self._info = info
        self.read_error_at = dict(read_error_at or {})
        self.write_error_at = dict(write_error_at or {})
        self.nan_at = set(nan_at or ())
        self.interrupt_at = interrupt_at
        self.sleep_at = dict(sleep_at or {})
        self.with_velocity = with_velocity
        self.tick = 0
        self.written: list[np.ndarray] = []
        self.zero_calls = 0
        self._is_open = False

    @property
    def info(self) -> DeviceInfo:
        return self._info

    @property
    def last_force(self) -> np.ndarray:
        return self.written[-1]

    def open(self) -> None:
        self._is_open = True

    def close(self) -> None:
        self.zero()
        self._is_open = False

    def read(self) -> DeviceState:
        k = self.tick
        if k in self.sleep_at:
            time.sleep(self.sleep_at.pop(k))
        if self.interrupt_at == k:
            self.interrupt_at = None
            raise KeyboardInterrupt
        if k in self.read_error_at:
            raise self.read_error_at.pop(k)
        p = np.array(self.path(k), dtype=float)
        if k in self.nan_at:
            p = np.array([math.nan, 0.0, 0.0])
        v = None
        if self.with_velocity:
            v = (p - np.array(self.path(k - 1), dtype=float)) / self._info.period_s
        return DeviceState(k * 1e-3, p, v)

    def write_force(self, force_n) -> None:
        k = self.tick
        if k in self.write_error_at:
            self.tick += 1
            raise self.write_error_at.pop(k)
        self.written.append(np.asarray(force_n, dtype=float).copy())
        self.tick += 1

    def zero(self) -> None:
        self.zero_calls += 1
        self.written.append(np.zeros(3))


@pytest.fixture
def scripted():
    """The :class:`ScriptedDevice` class."""
    return ScriptedDevice


@pytest.fixture
def flat_surface() -> Surface:
    """A flat surface at z = 0 over [-20, 20] mm."""
    return Surface(np.zeros((9, 9)), (5e-3, 5e-3), origin=(-0.02, -0.02))


@pytest.fixture
def timeout_error():
    return DeviceTimeout("scripted: no answer")
