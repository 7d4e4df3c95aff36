"""The one interface every haptic device speaks, with its data types and errors.

Frame and units (the device frame): x right, y away from the user, z up; metres, m/s,
newtons, seconds.  A device reports positions in its own workspace; placing the skin in that
workspace is ``palpation.scene``'s job, not the device's.

Contract
--------
* ``open()`` connects and leaves the force at zero; ``close()`` zeroes the force (best
  effort, never raising for a device that is already gone) and disconnects.  Both are
  idempotent.  A device is a context manager: leaving the ``with`` block closes it.
* ``read()`` returns the newest :class:`DeviceState`.
* ``write_force(f)`` commands a force (3,) in newtons; ``zero()`` commands zero force;
  ``emergency_zero()`` commands zero from another thread (the host's force deadline) without
  disturbing an exchange in flight.
* Every failure raises a :class:`DeviceError` subclass.  Implementations make sure no
  failure leaves a non-zero force standing: on an error they try to zero before raising.

``devices`` never imports ``depth`` or ``palpation``.
"""

from __future__ import annotations

import abc
import json
import math
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np

__all__ = [
    "DeviceInfo",
    "DeviceState",
    "DeviceError",
    "DeviceDisconnected",
    "DeviceTimeout",
    "ProtocolError",
    "DeviceRejected",
    "HapticDevice",
    "load_profile",
    "profile_names",
]


class DeviceError(Exception):
    """Any failure of a haptic device; the message names the device and the problem."""


class DeviceDisconnected(DeviceError):
    """The device went away (unplugged, port closed) or was never there."""


class DeviceTimeout(DeviceError):
    """The device did not answer within its deadline."""


class ProtocolError(DeviceError):
    """The device sent bytes that do not decode as its protocol (garbage, bad checksum, ...)."""


class DeviceRejected(ProtocolError):
    """The device understood a request and refused it (an ERROR answer: bad version, bad length, ...).

    Unlike line noise this is not retried: the same request would be refused again.
    """


def _vec3(value: Any, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,):
        raise ValueError(f"{what} must have 3 components, got {np.shape(value)}")
    return arr


@dataclass(frozen=True)
class DeviceInfo:
    """What a device is and what it may be asked to do (SI units).

    ``workspace_min_m`` / ``workspace_max_m`` bound the reachable box in the device frame;
    ``max_force_n`` is the largest continuous force; ``max_stiffness_n_per_m`` the largest
    stable virtual stiffness the maker quotes; ``damping_n_s_per_m`` the largest virtual
    damping; ``physical_damping_n_s_per_m`` the mechanism's own viscous damping (passivity
    bound, Colgate: b > K T / 2 + |B|; profiles give a lower bound); ``encoder_resolution_m``
    the position resolution at the tip; ``latency_s`` the delay from motion to the host's
    reading (sensing and link); ``nominal_rate_hz`` the servo rate it is built for.
    """

    name: str
    dof: int
    workspace_min_m: tuple[float, float, float]
    workspace_max_m: tuple[float, float, float]
    max_force_n: float
    max_stiffness_n_per_m: float
    damping_n_s_per_m: float
    nominal_rate_hz: float = 1000.0
    physical_damping_n_s_per_m: float = 0.0
    encoder_resolution_m: float = 0.0
    latency_s: float = 0.0
    vendor: str = ""
    notes: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        lo = tuple(float(x) for x in _vec3(self.workspace_min_m, "workspace_min_m"))
        hi = tuple(float(x) for x in _vec3(self.workspace_max_m, "workspace_max_m"))
        if not all(a < b for a, b in zip(lo, hi)):
            raise ValueError(f"{self.name}: workspace_min_m {lo} must be below workspace_max_m {hi}")
        for attr in ("max_force_n", "max_stiffness_n_per_m", "nominal_rate_hz"):
            val = float(getattr(self, attr))
            if not math.isfinite(val) or val <= 0:
                raise ValueError(f"{self.name}: {attr} must be positive, got {val!r}")
        for attr in ("damping_n_s_per_m", "physical_damping_n_s_per_m", "encoder_resolution_m", "latency_s"):
            val = float(getattr(self, attr))
            if not math.isfinite(val) or val < 0:
                raise ValueError(f"{self.name}: {attr} must be non-negative, got {val!r}")
        if self.dof not in (1, 2, 3, 6, 7):
            raise ValueError(f"{self.name}: dof must be 1, 2, 3, 6 or 7, got {self.dof!r}")
        object.__setattr__(self, "workspace_min_m", lo)
        object.__setattr__(self, "workspace_max_m", hi)

    @property
    def workspace_centre_m(self) -> np.ndarray:
        """Centre of the workspace box (3,), metres."""
        return (np.asarray(self.workspace_min_m) + np.asarray(self.workspace_max_m)) / 2.0

    @property
    def period_s(self) -> float:
        """Nominal servo period, seconds."""
        return 1.0 / self.nominal_rate_hz


@dataclass(frozen=True)
class DeviceState:
    """One reading of a device.

    ``t_s``: the device's (or host's) timestamp, seconds; ``position_m`` (3,) metres in the
    device frame; ``velocity_m_s`` (3,) m/s when the device measures it, else ``None``;
    ``buttons``: bit mask of pressed buttons; ``force_cut``: the device itself cut the force
    since the previous reading (its firmware keep-alive watchdog tripped), so whatever force the
    host believes is on is not: the host must treat the force as off and bring it back only by
    the engage rule (a device that then receives a non-zero command would otherwise apply it at
    once, skipping the ramp).
    """

    t_s: float
    position_m: np.ndarray
    velocity_m_s: np.ndarray | None = None
    buttons: int = 0
    force_cut: bool = False


class HapticDevice(abc.ABC):
    """Abstract haptic device: see the module docstring for the contract."""

    @property
    @abc.abstractmethod
    def info(self) -> DeviceInfo:
        """Static description and limits of the device."""

    @abc.abstractmethod
    def open(self) -> None:
        """Connect; force is zero afterwards.  Idempotent."""

    @abc.abstractmethod
    def close(self) -> None:
        """Zero the force (best effort) and disconnect.  Idempotent, never raises DeviceError."""

    @abc.abstractmethod
    def read(self) -> DeviceState:
        """Return the newest state.  Raises DeviceError on failure."""

    @abc.abstractmethod
    def write_force(self, force_n: np.ndarray) -> None:
        """Command a force (3,) newtons in the device frame.  Raises DeviceError on failure."""

    def zero(self) -> None:
        """Command zero force."""
        self.write_force(np.zeros(3))

    def emergency_zero(self) -> None:
        """Command zero force from *another thread* (a host-side deadline) while the owner's
        exchange may be in flight; must not disturb that exchange.  Default: :meth:`zero`
        (devices without an exchange of their own); drivers override it."""
        self.zero()

    @property
    def is_open(self) -> bool:
        """Whether the device is connected (implementations override when they know better)."""
        return getattr(self, "_is_open", False)

    def __enter__(self) -> "HapticDevice":
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _profiles() -> dict[str, dict[str, Any]]:
    from assets import asset_path

    with open(asset_path("devices", "profiles.json"), encoding="utf-8") as fh:
        data = json.load(fh)
    return {key: value for key, value in data["profiles"].items()}


def profile_names() -> list[str]:
    """Names of the bundled device profiles."""
    return sorted(_profiles())


def load_profile(name: str) -> DeviceInfo:
    """Load a bundled device profile (``assets/devices/profiles.json``) by name, e.g. ``"touch"``."""
    profiles = _profiles()
    key = name.lower()
    if key not in profiles:
        raise KeyError(f"unknown device profile {name!r}; known: {', '.join(sorted(profiles))}")
    entry = dict(profiles[key])
    entry.pop("source", None)
    entry.pop("sources", None)
    return DeviceInfo(**entry)
