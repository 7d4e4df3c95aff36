"""An emulated raw-HID haptic device behind the calls hidapi's ``hid`` module offers.

There is no kernel HID emulation on the CI machines (uhid needs root), so the emulation sits
one level up: :class:`EmulatedHidBackend` has ``enumerate(vendor_id, product_id)`` and
``device()`` like the ``hid`` module, and its handles have ``open``, ``open_path``,
``set_nonblocking``, ``read(max_length, timeout_ms)``, ``write``, ``get_feature_report``,
``get_product_string``... with hidapi's behaviour: ``read`` returns ``[]`` when no report came
in time, failures raise ``OSError`` (hidapi's ``IOError``).  Passing the backend to
:class:`devices.hid.HidHapticDevice` is the only difference from a real device.

The firmware answers each FORCE output report with one STATE input report and, when the host
asks for a report with none queued, produces the next periodic one (a USB interrupt endpoint
is polled by the host, so the device's report rate follows the host's polling).  Each STATE
is one tick of the mechanism (lockstep, as the serial emulators).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import numpy as np

from devices.base import DeviceInfo, ProtocolError, load_profile
from devices.emulators.firmware import FirmwareCore, ScriptedMechanism
from devices.hid import (DEFAULT_PID, DEFAULT_VID, HID_PROTOCOL_VERSION, REPORT_DESCRIPTION, REPORT_SIZE,
                         Description, decode_force_report, encode_description, encode_state_report)

__all__ = ["EmulatedHidFirmware", "EmulatedHidBackend", "EmulatedHidHandle", "hid_emulator"]


class EmulatedHidFirmware:
    """The device side of the raw-HID report format, with fault knobs and a power switch."""

    def __init__(self, core: FirmwareCore, vid: int = DEFAULT_VID, pid: int = DEFAULT_PID,
                 serial: str = "EMU0001", keepalive_ms: int = 100) -> None:
        self.core = core
        self.vid, self.pid, self.serial = vid, pid, serial
        self.description = Description.from_info(core.info, HID_PROTOCOL_VERSION, keepalive_ms)
        self.plugged = True
        self.generation = 0
        self._queue: deque[tuple[float, bytes]] = deque()
        self._counter = 0
        self._force_seq = 0
        self._cond = threading.Condition(core.lock)

    # knobs -----------------------------------------------------------------------------------
    def inject(self, **knobs: Any) -> None:
        with self.core.lock:
            self.core.faults.set(**knobs)

    def unplug(self) -> None:
        with self.core.lock:
            self.plugged = False
            self._queue.clear()
            self.core.power_off()

    def replug(self) -> None:
        with self.core.lock:
            self.plugged = True
            self.generation += 1

    @property
    def applied_force(self) -> np.ndarray:
        self.core.watchdog(time.monotonic())
        return self.core.applied_force

    # reports --------------------------------------------------------------------------------
    def _state_report(self) -> bytes:
        state = self.core.sample()
        self._counter = (self._counter + 1) & 0xFF
        echo = self._force_seq + self.core.faults.echo_seq_offset
        return encode_state_report(self._counter, echo, self.core.status_bits(), state.buttons,
                                   int(round(state.t_s * 1e6)), state.position_m, state.velocity_m_s)

    def _enqueue(self, report: bytes) -> None:
        faults = self.core.faults
        now = time.monotonic()
        if faults.take("drop_replies"):
            return
        if faults.heartbeat_every and self.core.answers % faults.heartbeat_every == 0:
            self._queue.append((now, bytes([0x04]) + bytes(REPORT_SIZE - 1)))
        if faults.take("garbage_replies"):
            self._queue.append((now, faults.rng.integers(0, 256, max(1, faults.garbage_bytes),
                                                         dtype=np.uint8).tobytes()))
        if faults.take("corrupt_replies"):
            data = bytearray(report)
            data[12] ^= 0x40
            report = bytes(data)
        if faults.take("truncate_replies"):
            report = report[:REPORT_SIZE // 2]
        self._queue.append((now + faults.delay_s, report))

    def host_write(self, data: bytes) -> None:
        with self.core.lock:
            now = time.monotonic()
            self.core.watchdog(now)
            try:
                seq, _flags, force = decode_force_report(data)
            except ProtocolError:
                return                      # firmware ignores a bad output report
            self.core.host_seen(now)
            if not self.core.faults.take("ignore_forces"):
                self._force_seq = seq
                self.core.command_force(force)
            self._enqueue(self._state_report())

    def host_read(self, timeout_s: float) -> bytes | None:
        """The next input report, waiting up to ``timeout_s`` (0: only what is queued)."""
        deadline = time.monotonic() + timeout_s
        with self.core.lock:
            self.core.watchdog(time.monotonic())
            if not self._queue and timeout_s > 0:
                self._enqueue(self._state_report())
            while True:
                now = time.monotonic()
                if self._queue and self._queue[0][0] <= now:
                    return self._queue.popleft()[1]
                if now >= deadline:
                    return None
                wake = deadline if not self._queue else min(deadline, self._queue[0][0])
                self._cond.wait(max(0.0, wake - now))

    def feature_report(self, report_id: int) -> bytes | None:
        with self.core.lock:
            if self.core.faults.no_handshake or report_id != REPORT_DESCRIPTION:
                return None
            self.core.start_session()   # reading the DESCRIPTION starts a session:
            self._force_seq = 0         # force off, nothing applied yet
            return encode_description(self.description)


class EmulatedHidHandle:
    """One open handle, as ``hid.device()`` returns."""

    def __init__(self, backend: "EmulatedHidBackend") -> None:
        self._backend = backend
        self._fw: EmulatedHidFirmware | None = None
        self._generation = -1
        self._nonblocking = False

    def _attach(self, fw: EmulatedHidFirmware | None) -> None:
        if fw is None or not fw.plugged:
            raise OSError("open failed")
        self._fw, self._generation = fw, fw.generation

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None:
        self._attach(self._backend.find(vendor_id, product_id, serial_number))

    def open_path(self, path: bytes) -> None:
        self._attach(self._backend.find_path(path))

    def _live(self) -> EmulatedHidFirmware:
        fw = self._fw
        if fw is None or not fw.plugged or fw.generation != self._generation:
            raise OSError("read error" if fw is not None else "not open")
        return fw

    def set_nonblocking(self, value: int) -> int:
        self._live()
        self._nonblocking = bool(value)
        return 0

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        fw = self._live()
        timeout_s = timeout_ms / 1e3 if timeout_ms > 0 else (0.0 if self._nonblocking else 1.0)
        report = fw.host_read(timeout_s)
        self._live()
        return list(report[:max_length]) if report is not None else []

    def write(self, data) -> int:
        fw = self._live()
        raw = bytes(data)
        fw.host_write(raw)
        return len(raw)

    def get_feature_report(self, report_id: int, max_length: int) -> list[int]:
        report = self._live().feature_report(report_id)
        return list(report[:max_length]) if report is not None else []

    def send_feature_report(self, data) -> int:
        self._live()
        return len(bytes(data))

    def get_product_string(self) -> str:
        return self._live().description.name

    def get_manufacturer_string(self) -> str:
        return "skin-palpation emulator"

    def get_serial_number_string(self) -> str:
        return self._live().serial

    def close(self) -> None:
        self._fw = None


class EmulatedHidBackend:
    """Stands in for hidapi's ``hid`` module: ``enumerate()`` and ``device()``."""

    def __init__(self, *devices: EmulatedHidFirmware) -> None:
        self.devices = list(devices)

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict[str, Any]]:
        out = []
        for i, fw in enumerate(self.devices):
            if not fw.plugged or (vendor_id and fw.vid != vendor_id) or (product_id and fw.pid != product_id):
                continue
            out.append({"path": f"emulated:{i}".encode(), "vendor_id": fw.vid, "product_id": fw.pid,
                        "serial_number": fw.serial, "release_number": 0x0100,
                        "manufacturer_string": "skin-palpation emulator", "product_string": fw.description.name,
                        "usage_page": 0xFF00, "usage": 0x01, "interface_number": 0})
        return out

    def device(self) -> EmulatedHidHandle:
        return EmulatedHidHandle(self)

    def find(self, vid: int, pid: int, serial: str | None) -> EmulatedHidFirmware | None:
        for fw in self.devices:
            if fw.plugged and fw.vid == vid and fw.pid == pid and (serial is None or fw.serial == serial):
                return fw
        return None

    def find_path(self, path: bytes) -> EmulatedHidFirmware | None:
        try:
            index = int(bytes(path).decode().split(":")[1])
            return self.devices[index]
        except (ValueError, IndexError):
            return None


def hid_emulator(mechanism=None, info: DeviceInfo | None = None, keepalive_ms: int = 100,
                 vid: int = DEFAULT_VID, pid: int = DEFAULT_PID) -> tuple[EmulatedHidBackend, EmulatedHidFirmware]:
    """A backend with one emulated device (``sim`` profile, scripted mechanism by default)."""
    if info is None:
        info = DeviceInfo(**{**load_profile("sim").__dict__, "name": "HID emulator"})
    core = FirmwareCore(mechanism if mechanism is not None else ScriptedMechanism(info), info,
                        keepalive_s=keepalive_ms / 1e3)
    fw = EmulatedHidFirmware(core, vid, pid, keepalive_ms=keepalive_ms)
    return EmulatedHidBackend(fw), fw
