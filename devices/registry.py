"""Open a device from a URI: ``sim:<stroke>``, ``serial:<port>[?protocol=...]``, ``hid:<vid>:<pid>``.

Each scheme maps to an opener ``f(rest: str, **options) -> HapticDevice`` in its own module,
imported only when used.  A scheme's module registers nothing at import time: the table below
is the one place that lists them.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

from devices.base import DeviceError, HapticDevice

__all__ = ["open_device", "SCHEMES", "UnknownDeviceURI"]

#: scheme -> "module:function" of its opener.
SCHEMES: dict[str, str] = {
    "sim": "devices.sim:open_sim",
}


class UnknownDeviceURI(DeviceError, ValueError):
    """A device URI that names no known scheme or is malformed."""


def _opener(scheme: str) -> Callable[..., HapticDevice]:
    module_name, func_name = SCHEMES[scheme].split(":")
    return getattr(importlib.import_module(module_name), func_name)


def open_device(uri: str, **options: Any) -> HapticDevice:
    """Create the device a URI names (not yet opened: use it as a context manager).

    Raises :class:`UnknownDeviceURI` for an unknown scheme or malformed URI.
    """
    if not isinstance(uri, str) or ":" not in uri:
        raise UnknownDeviceURI(
            f"device URI must look like 'scheme:rest' (schemes: {', '.join(sorted(SCHEMES))}), got {uri!r}"
        )
    scheme, rest = uri.split(":", 1)
    if scheme not in SCHEMES:
        raise UnknownDeviceURI(f"unknown device scheme {scheme!r} in {uri!r}; known: {', '.join(sorted(SCHEMES))}")
    return _opener(scheme)(rest, **options)
