"""What a device says about itself in its handshake (DIY HELLO_REPLY, HID DESCRIPTION).

Both protocols carry the same fields (``devices/PROTOCOL.md`` 1.5 and 2); this module holds
them once, checks them once, and turns them into a :class:`devices.base.DeviceInfo`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from devices.base import DeviceInfo, ProtocolError

__all__ = ["Description", "build_description"]


@dataclass(frozen=True)
class Description:
    """A device's self-description (SI units)."""

    version: int
    dof: int
    velocity_measured: bool
    keepalive_ms: int
    rate_hz: int
    max_force_n: float
    max_stiffness_n_per_m: float
    damping_n_s_per_m: float
    physical_damping_n_s_per_m: float
    workspace_min_m: tuple[float, float, float]
    workspace_max_m: tuple[float, float, float]
    name: str

    @property
    def floats(self) -> list[float]:
        """The 10 float fields in wire order: limits, then workspace min and max."""
        return [self.max_force_n, self.max_stiffness_n_per_m, self.damping_n_s_per_m,
                self.physical_damping_n_s_per_m, *self.workspace_min_m, *self.workspace_max_m]

    def to_info(self, vendor: str, extra: dict[str, Any]) -> DeviceInfo:
        return DeviceInfo(name=self.name, dof=self.dof, workspace_min_m=self.workspace_min_m,
                          workspace_max_m=self.workspace_max_m, max_force_n=self.max_force_n,
                          max_stiffness_n_per_m=self.max_stiffness_n_per_m,
                          damping_n_s_per_m=self.damping_n_s_per_m,
                          physical_damping_n_s_per_m=self.physical_damping_n_s_per_m,
                          nominal_rate_hz=float(self.rate_hz), vendor=vendor,
                          extra={"keepalive_ms": self.keepalive_ms, "velocity_measured": self.velocity_measured,
                                 "protocol_version": self.version, **extra})

    @classmethod
    def from_info(cls, info: DeviceInfo, version: int, keepalive_ms: int = 100,
                  velocity_measured: bool = True) -> "Description":
        """The description a device with these limits sends (emulators, tests)."""
        return cls(version, info.dof, velocity_measured, int(keepalive_ms), int(info.nominal_rate_hz),
                   float(info.max_force_n), float(info.max_stiffness_n_per_m), float(info.damping_n_s_per_m),
                   float(info.physical_damping_n_s_per_m), tuple(info.workspace_min_m),
                   tuple(info.workspace_max_m), info.name)


def build_description(what: str, version: int, dof: int, flags: int, keepalive_ms: int, rate_hz: int,
                      floats: Any, name: str) -> Description:
    """Check decoded fields and build the :class:`Description`; raises ProtocolError naming the field.

    ``floats``: max force (N), max stiffness (N/m), virtual damping (N s/m), physical damping
    (N s/m), workspace min (3, m), workspace max (3, m).
    """
    values = np.asarray(floats, dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ProtocolError(f"{what} holds a non-finite limit or workspace value")
    if dof not in (1, 2, 3, 6, 7):
        raise ProtocolError(f"{what} dof {dof} is not one of 1, 2, 3, 6, 7")
    max_force, stiffness, damping, physical = (float(v) for v in values[:4])
    if not (max_force > 0 and stiffness > 0 and damping >= 0 and physical >= 0 and rate_hz > 0
            and keepalive_ms > 0):
        raise ProtocolError(f"{what} limits out of range: max force {max_force} N, stiffness "
                            f"{stiffness} N/m, damping {damping} N s/m, physical damping {physical} "
                            f"N s/m, rate {rate_hz} Hz, keep-alive {keepalive_ms} ms")
    lo, hi = tuple(values[4:7].tolist()), tuple(values[7:10].tolist())
    if not all(a < b for a, b in zip(lo, hi)) or max(map(abs, lo + hi)) > 10.0:
        raise ProtocolError(f"{what} workspace {lo}..{hi} m is empty or absurd")
    return Description(version, dof, bool(flags & 1), keepalive_ms, rate_hz, max_force, stiffness, damping,
                       physical, lo, hi, name)
