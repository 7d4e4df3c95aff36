"""Raw-HID haptic devices over hidapi, in the project's 64-byte report format.

Reports (all 64 bytes including the report id; little-endian; the last two bytes are a
CRC-16/CCITT-FALSE over bytes 0..61; full table in ``devices/PROTOCOL.md``):

* input report ``0x01`` STATE: counter, echoed force sequence, status, buttons, device time
  (µs, u32), position 3 float32 (m), velocity 3 float32 (m/s, NaN when not measured);
* output report ``0x02`` FORCE: sequence, flags, force 3 float32 (N);
* feature report ``0x03`` DESCRIPTION: protocol version, dof, flags, keep-alive (ms), rate
  (Hz), max force (N), max stiffness (N/m), damping (N s/m), workspace min/max (m), name.

A HID device streams input reports; the driver reads the newest one and writes a force
report per servo tick (which also feeds the firmware's keep-alive).  Each STATE echoes the
``seq`` of the last FORCE report the device applied, and the driver checks it: an echo up to
``max_echo_lag`` reports behind the last one sent is a report produced before the newest force
arrived (counted in ``stats["echo_lag"]``); an echo that stays behind for
``max_stale_echoes`` consecutive reads (the device is not applying forces), or one that was
never sent recently (another host, a reset device), is a :class:`ProtocolError` -- the fault
path then zeroes the force.  :data:`REPORT_DESCRIPTOR` is the USB HID report descriptor a
device in this format declares (vendor page 0xFF00; reports 1 in, 2 out, 3 feature, 63 bytes
each after the id); ``assets/firmware/hid_haptic`` is a reference firmware.  ``backend`` is the module
that provides ``enumerate()`` and ``device()`` - hidapi's ``hid`` by default; tests pass
:class:`devices.emulators.hid.EmulatedHidBackend`, which offers the same calls.

URI: ``hid:<vid>:<pid>[:<serial>][?timeout_ms=...]`` with vid/pid in hexadecimal.
"""

from __future__ import annotations

import struct
import threading
import time
from dataclasses import replace
from typing import Any
from urllib.parse import parse_qsl

import numpy as np

from devices.base import (DeviceDisconnected, DeviceInfo, DeviceState, DeviceTimeout, HapticDevice,
                          ProtocolError)
from devices.description import Description, build_description
from devices.framing import append_crc16, device_cut_force, pack_f32, strip_crc16, unpack_f32
from devices.link import PERMISSION_HINT, LinkDevice, option_float

__all__ = ["REPORT_DESCRIPTOR", "REPORT_SIZE", "REPORT_STATE", "REPORT_FORCE", "REPORT_DESCRIPTION", "HID_PROTOCOL_VERSION",
           "Description", "encode_state_report", "decode_state_report", "encode_force_report",
           "decode_force_report", "encode_description", "decode_description", "HidHapticDevice",
           "open_hid", "parse_hid_uri", "DEFAULT_VID", "DEFAULT_PID"]

REPORT_SIZE = 64
REPORT_STATE, REPORT_FORCE, REPORT_DESCRIPTION = 0x01, 0x02, 0x03
HID_PROTOCOL_VERSION = 1
#: pid.codes open-source vendor id and its test product id: for prototypes only; a device
#: that ships gets its own pair and is opened by ``hid:<vid>:<pid>``.
DEFAULT_VID, DEFAULT_PID = 0x1209, 0x0001
_BODY = REPORT_SIZE - 2
_NAME_BYTES = 12
_DESC = struct.Struct("<BBBBHHffff3f3f12s")

#: The USB HID report descriptor of the format (also in ``devices/PROTOCOL.md`` and the
#: reference firmware ``assets/firmware/hid_haptic/hid_protocol.h``, which a test compares).
REPORT_DESCRIPTOR = bytes([
    0x06, 0x00, 0xFF,        # Usage Page (Vendor Defined 0xFF00)
    0x09, 0x01,              # Usage (0x01)
    0xA1, 0x01,              # Collection (Application)
    0x15, 0x00,              #   Logical Minimum (0)
    0x26, 0xFF, 0x00,        #   Logical Maximum (255)
    0x75, 0x08,              #   Report Size (8)
    0x85, REPORT_STATE,      #   Report ID (1): STATE, device -> host
    0x95, REPORT_SIZE - 1,   #   Report Count (63)
    0x09, 0x02,              #   Usage (0x02)
    0x81, 0x02,              #   Input (Data, Var, Abs)
    0x85, REPORT_FORCE,      #   Report ID (2): FORCE, host -> device
    0x95, REPORT_SIZE - 1,   #   Report Count (63)
    0x09, 0x03,              #   Usage (0x03)
    0x91, 0x02,              #   Output (Data, Var, Abs)
    0x85, REPORT_DESCRIPTION,  # Report ID (3): DESCRIPTION, feature
    0x95, REPORT_SIZE - 1,   #   Report Count (63)
    0x09, 0x04,              #   Usage (0x04)
    0xB1, 0x02,              #   Feature (Data, Var, Abs)
    0xC0,                    # End Collection
])


def _finish(report: bytes) -> bytes:
    return append_crc16(report.ljust(_BODY, b"\0"))


def _check(data: Any, report_id: int, what: str) -> bytes:
    """Bytes of a received report after id, length and CRC checks; raises ProtocolError."""
    try:
        raw = bytes(data)
    except (TypeError, ValueError):
        raise ProtocolError(f"{what} report is not bytes") from None
    if len(raw) != REPORT_SIZE:
        raise ProtocolError(f"{what} report of {len(raw)} bytes, expected {REPORT_SIZE}")
    if raw[0] != report_id:
        raise ProtocolError(f"{what} report id 0x{raw[0]:02X}, expected 0x{report_id:02X}")
    return strip_crc16(raw, f"{what} report")


def encode_state_report(counter: int, force_seq: int, status: int, buttons: int, t_us: int,
                        position_m, velocity_m_s) -> bytes:
    vel = [float("nan")] * 3 if velocity_m_s is None else list(velocity_m_s)
    head = struct.pack("<BBBBHI", REPORT_STATE, counter & 0xFF, force_seq & 0xFF, status & 0xFF,
                       buttons & 0xFFFF, t_us & 0xFFFFFFFF)
    return _finish(head + pack_f32(position_m) + pack_f32(vel))


def decode_state_report(data: Any) -> tuple[int, int, int, int, int, np.ndarray, np.ndarray | None]:
    """``(counter, force_seq, status, buttons, t_us, position, velocity|None)``; raises ProtocolError."""
    body = _check(data, REPORT_STATE, "STATE")
    _, counter, force_seq, status, buttons, t_us = struct.unpack_from("<BBBBHI", body)
    pos = unpack_f32(body[10:22], 3, "STATE position")
    vel = unpack_f32(body[22:34], 3, "STATE velocity", allow_nan=True)
    return counter, force_seq, status, buttons, t_us, pos, (None if np.isnan(vel).any() else vel)


def encode_force_report(seq: int, force_n, flags: int = 0) -> bytes:
    return _finish(struct.pack("<BBBB", REPORT_FORCE, seq & 0xFF, flags & 0xFF, 0) + pack_f32(force_n))


def decode_force_report(data: Any) -> tuple[int, int, np.ndarray]:
    """``(seq, flags, force)``; raises ProtocolError."""
    body = _check(data, REPORT_FORCE, "FORCE")
    _, seq, flags, _ = struct.unpack_from("<BBBB", body)
    return seq, flags, unpack_f32(body[4:16], 3, "FORCE")


def encode_description(desc: Description) -> bytes:
    name = desc.name.encode("utf-8")[:_NAME_BYTES]
    return _finish(_DESC.pack(REPORT_DESCRIPTION, desc.version, desc.dof, 1 if desc.velocity_measured else 0,
                              desc.keepalive_ms, desc.rate_hz, *desc.floats, name))


def decode_description(data: Any) -> Description:
    """Decode and check the DESCRIPTION feature report; raises ProtocolError."""
    body = _check(data, REPORT_DESCRIPTION, "DESCRIPTION")
    fields = _DESC.unpack_from(body)
    _, version, dof, flags, keepalive_ms, rate_hz = fields[:6]
    floats = np.array(fields[6:16], dtype=np.float64)
    if version != HID_PROTOCOL_VERSION:
        raise ProtocolError(f"DESCRIPTION protocol version {version}, this host speaks {HID_PROTOCOL_VERSION}")
    name = fields[16].rstrip(b"\0").decode("utf-8", errors="replace")
    return build_description("DESCRIPTION", version, dof, flags, keepalive_ms, rate_hz, floats, name)


def _hex_id(text: str, what: str) -> int:
    try:
        value = int(text, 16)
    except ValueError:
        raise ValueError(f"HID {what} {text!r} is not a hexadecimal number (e.g. 1209)") from None
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f"HID {what} {text!r} is out of range 0..ffff")
    return value


def parse_hid_uri(rest: str) -> tuple[int, int, str | None, dict[str, str]]:
    """``<vid>:<pid>[:<serial>][?options]`` -> (vid, pid, serial or None, options)."""
    ids, _, query = rest.partition("?")
    parts = ids.split(":", 2)
    if len(parts) < 2 or not parts[0] or not parts[1]:
        raise ValueError(f"HID device URI must be hid:<vid>:<pid>[:<serial>] in hex, got hid:{rest}")
    serial = parts[2] if len(parts) == 3 and parts[2] else None
    return _hex_id(parts[0], "vendor id"), _hex_id(parts[1], "product id"), serial, dict(parse_qsl(query))


class HidHapticDevice(LinkDevice):
    """A raw-HID haptic device (see the module docstring).

    Parameters
    ----------
    vid, pid : int
        USB vendor and product id.
    serial : str, optional
        USB serial number, to pick one of several identical devices.
    backend : module-like, optional
        Provides ``enumerate(vid, pid)`` and ``device()`` (default: hidapi's ``hid``).
    timeout_ms, max_speed_m_s
        As for the serial drivers.
    """

    answers_force = False

    def __init__(self, vid: int, pid: int, serial: str | None = None, backend: Any = None,
                 timeout_ms: Any = 100.0, max_speed_m_s: Any = 2.0, max_bad_reports: Any = 8,
                 max_echo_lag: Any = 4, max_stale_echoes: Any = 50, **unknown: Any) -> None:
        if unknown:
            raise ValueError(f"unknown option(s) for a HID device: {', '.join(sorted(unknown))}")
        self.vid, self.pid, self.serial = int(vid), int(pid), serial
        ident = f"{self.vid:04x}:{self.pid:04x}" + (f":{serial}" if serial else "")
        super().__init__(f"HID device {ident}", timeout_s=option_float(timeout_ms, "timeout_ms") / 1e3,
                         max_speed_m_s=option_float(max_speed_m_s, "max_speed_m_s"))
        self.max_bad_reports = int(option_float(max_bad_reports, "max_bad_reports"))
        self.max_echo_lag = int(option_float(max_echo_lag, "max_echo_lag"))
        self.max_stale_echoes = int(option_float(max_stale_echoes, "max_stale_echoes"))
        self._stale_echoes = 0
        self._last_echo = -1
        self._backend = backend
        self._dev: Any = None
        self._seq = 0
        self._send_lock = threading.Lock()
        self.description: Description | None = None
        self.last_status = 0

    def _hid(self) -> Any:
        if self._backend is None:
            import hid

            self._backend = hid
        return self._backend

    def _handle(self) -> Any:
        if self._dev is None:
            raise DeviceDisconnected(f"{self.label} is not open")
        return self._dev

    def _connect(self) -> DeviceInfo:
        self.last_status = 0  # a new session (the description read clears the cut latch): no cut seen yet
        backend = self._hid()
        found = [d for d in backend.enumerate(self.vid, self.pid)
                 if self.serial is None or d.get("serial_number") == self.serial]
        if not found:
            raise DeviceDisconnected(f"no {self.label} connected (palpate devices lists what is)")
        dev = backend.device()
        try:
            if self.serial is None:
                dev.open(self.vid, self.pid)
            else:
                dev.open(self.vid, self.pid, self.serial)
        except (OSError, ValueError) as exc:
            raise DeviceDisconnected(f"cannot open {self.label} ({exc}); if it is listed by "
                                     f"'palpate devices', {PERMISSION_HINT}") from exc
        self._dev = dev
        self._reset_device_clock()
        self._seq = 0               # the device echoes 0 until it has applied a first force
        self._stale_echoes = 0
        self._last_echo = -1
        try:
            dev.set_nonblocking(1)
            raw = dev.get_feature_report(REPORT_DESCRIPTION, REPORT_SIZE)
        except (OSError, ValueError) as exc:
            raise DeviceTimeout(f"{self.label} did not answer the DESCRIPTION feature report: {exc}") from exc
        if not raw:
            raise DeviceTimeout(f"{self.label} returned no DESCRIPTION feature report; is it running "
                                "the palpation raw-HID firmware?")
        desc = decode_description(raw)
        self.description = desc
        product = ""
        try:
            product = dev.get_product_string() or ""
        except (OSError, ValueError):
            pass
        if not desc.name:
            desc = replace(desc, name=product or self.label)
        return desc.to_info("raw-HID (palpation report format v1)",
                            {"vid": self.vid, "pid": self.pid, "serial": self.serial, "product": product,
                             "protocol": "hid"})

    def _disconnect(self) -> None:
        dev, self._dev = self._dev, None
        if dev is not None:
            try:
                dev.close()
            except Exception:  # noqa: BLE001 - a vanished device may fail to close
                pass

    def _read_report(self, timeout_ms: int) -> list[int]:
        try:
            handle = self._handle()
            data = handle.read(REPORT_SIZE, timeout_ms) if timeout_ms > 0 else handle.read(REPORT_SIZE)
        except (OSError, ValueError) as exc:
            raise DeviceDisconnected(f"{self.label} went away: {exc}") from exc
        return data or []

    def _send_force(self, force_n: np.ndarray) -> None:
        with self._send_lock:
            self._seq = (self._seq + 1) & 0xFF
            self._write_report(encode_force_report(self._seq, force_n))

    def _send_unsolicited_zero(self) -> None:
        self._send_force(np.zeros(3))

    def _write_report(self, report: bytes) -> None:
        try:
            written = self._handle().write(report)
        except (OSError, ValueError) as exc:
            raise DeviceDisconnected(f"{self.label} went away while writing: {exc}") from exc
        if written is not None and written < 0:
            raise DeviceDisconnected(f"{self.label}: write failed (device unplugged?)")

    def _send_poll(self) -> None:
        """Input reports stream on their own: nothing to ask."""

    def _flush(self) -> None:
        if self._dev is not None:
            while self._read_report(0):
                pass

    def _receive_state(self, deadline: float) -> DeviceState:
        newest = None
        bad: list[str] = []
        while True:
            wait_ms = 0 if newest is not None else max(1, int((deadline - time.monotonic()) * 1e3))
            data = self._read_report(wait_ms if newest is None else 0)
            if not data:
                if newest is not None:
                    break
                if time.monotonic() >= deadline:
                    detail = f"; {len(bad)} bad report(s) dropped, last: {bad[-1]}" if bad else ""
                    raise DeviceTimeout(f"{self.label}: no input report within "
                                        f"{self.timeout_s * 1e3:.0f} ms{detail}")
                continue
            if data[0] != REPORT_STATE and len(data) == REPORT_SIZE:
                self.stats["skipped_frames"] += 1
                continue
            try:
                newest = decode_state_report(data)
            except ProtocolError as exc:
                self.stats["bad_frames"] += 1
                bad.append(str(exc))
                if len(bad) >= self.max_bad_reports:
                    raise ProtocolError(f"{self.label}: {len(bad)} bad input reports in a row; "
                                        f"last: {bad[-1]}") from None
        _, echoed, status, buttons, t_us, pos, vel = newest
        self._check_echo(echoed)
        cut = device_cut_force(status, self.last_status)
        self.last_status = status
        return DeviceState(t_s=self._device_time(t_us), position_m=pos, velocity_m_s=vel, buttons=buttons,
                           force_cut=cut)


    def _check_echo(self, echoed: int) -> None:
        """Is the device applying the forces sent?  (See the module docstring.)"""
        lag = (self._seq - echoed) & 0xFF
        stuck = echoed == self._last_echo
        self._last_echo = echoed
        if lag == 0:
            self._stale_echoes = 0
            return
        self.stats["echo_lag"] = self.stats.get("echo_lag", 0) + 1
        self._stale_echoes = self._stale_echoes + 1 if stuck else 1
        if stuck and (self._stale_echoes > self.max_stale_echoes or lag > self.max_echo_lag):
            raise ProtocolError(f"{self.label}: {self._stale_echoes} input reports in a row echo force seq "
                                f"{echoed}, {lag} behind the last sent ({self._seq}): the device is not "
                                "applying forces")
        if lag > self.max_echo_lag:
            raise ProtocolError(f"{self.label}: input report echoes force seq {echoed}, not among the last "
                                f"{self.max_echo_lag} sent (last {self._seq}); another host or a reset device?")


def open_hid(rest: str, **options: Any) -> HapticDevice:
    """Opener for ``hid:`` URIs; the device is not opened yet."""
    vid, pid, serial, query = parse_hid_uri(rest)
    return HidHapticDevice(vid, pid, serial, **{**query, **options})
