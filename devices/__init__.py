"""Haptic devices behind one interface (:class:`devices.base.HapticDevice`).

``devices.base`` (interface, data, errors, profiles), ``devices.sim`` (simulated stylus),
``devices.serial_*`` / ``devices.hid`` (real hardware), ``devices.registry`` (URIs and discovery).
``devices`` never imports ``depth`` or ``palpation``.
"""

from devices.base import (DeviceDisconnected, DeviceError, DeviceInfo, DeviceState, DeviceTimeout,
                          HapticDevice, ProtocolError, load_profile)

__all__ = ["DeviceDisconnected", "DeviceError", "DeviceInfo", "DeviceState", "DeviceTimeout",
           "HapticDevice", "ProtocolError", "load_profile"]
