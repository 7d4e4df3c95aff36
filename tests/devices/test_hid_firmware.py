"""The reference raw-HID firmware in assets/firmware/hid_haptic: its protocol core, built for the
PC with g++, is driven by the Python HID driver (through an hidapi-like backend that forwards
each call to the process); the TinyUSB sketch compiles against a stub of the USB stack.

Skipped (with the reason) where no C++ compiler is installed.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from assets import asset_path
from devices.base import ProtocolError
from devices.hid import REPORT_DESCRIPTOR, REPORT_SIZE, HidHapticDevice, encode_force_report

CXX = shutil.which("g++") or shutil.which("clang++")
pytestmark = pytest.mark.skipif(CXX is None, reason="no C++ compiler (g++/clang++) to build the firmware")
FIRMWARE = asset_path("firmware", "hid_haptic")


class HostFirmware:
    """The C++ core behind a pipe, with the hidapi calls HidHapticDevice makes."""

    def __init__(self, binary):
        self.proc = subprocess.Popen([str(binary)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.queue: list[bytes] = []

    def ask(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline().strip()

    def shutdown(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=5)

    def close(self):  # the driver's handle.close(): the device stays
        pass

    # hidapi backend / handle
    def enumerate(self, vid=0, pid=0):
        return [{"path": b"host", "vendor_id": 0x1209, "product_id": 0x0001, "serial_number": "HOST"}]

    def device(self):
        return self

    def open(self, *args):
        pass

    def set_nonblocking(self, value):
        return 0

    def get_feature_report(self, report_id, length):
        return list(bytes.fromhex(self.ask("D").split()[1]))

    def get_product_string(self):
        return "HID host build"

    def write(self, data):
        answer = self.ask("F " + bytes(data).hex())
        if answer.startswith("S "):
            self.queue.append(bytes.fromhex(answer.split()[1]))
        return len(bytes(data))

    def read(self, length, timeout_ms=0):
        if not self.queue and timeout_ms > 0:
            self.queue.append(bytes.fromhex(self.ask("R").split()[1]))
        return list(self.queue.pop(0)) if self.queue else []

    def applied(self) -> np.ndarray:
        return np.array([float(x) for x in self.ask("A").split()[1:]])


@pytest.fixture(scope="module")
def host_binary(tmp_path_factory):
    from tests.devices.test_firmware import build_host

    return build_host(FIRMWARE, tmp_path_factory.mktemp("hidfw") / "hid_host")


@pytest.fixture
def firmware(host_binary):
    fw = HostFirmware(host_binary)
    yield fw
    fw.shutdown()


def test_descriptor_of_the_firmware_is_the_published_one(firmware):
    assert bytes.fromhex(firmware.ask("H").split()[1]) == REPORT_DESCRIPTOR
    # and it declares reports 1 (input), 2 (output), 3 (feature) of 63 bytes after the id
    items, i, current = {}, 0, {}
    while i < len(REPORT_DESCRIPTOR):
        prefix = REPORT_DESCRIPTOR[i]
        size = {0: 0, 1: 1, 2: 2, 3: 4}[prefix & 3]
        value = int.from_bytes(REPORT_DESCRIPTOR[i + 1:i + 1 + size], "little")
        tag = prefix & 0xFC
        if tag in (0x74, 0x94, 0x84):
            current[tag] = value
        elif tag in (0x80, 0x90, 0xB0):
            items[current[0x84]] = (tag, current[0x74] * current[0x94] // 8)
        i += 1 + size
    assert items == {1: (0x80, REPORT_SIZE - 1), 2: (0x90, REPORT_SIZE - 1), 3: (0xB0, REPORT_SIZE - 1)}


def test_python_driver_drives_the_reference_hid_firmware(firmware):
    dev = HidHapticDevice(0x1209, 0x0001, backend=firmware, timeout_ms=500)
    with dev:
        assert dev.info.name == "HID host" and dev.info.max_force_n == 2.0
        dev.read()
        dev.write_force(np.array([0.0, 0.0, 1.0]))
        state = dev.read()
        assert state.position_m[2] == pytest.approx(1.0 / 400.0, rel=1e-5)   # spring of 400 N/m
        np.testing.assert_allclose(firmware.applied(), [0.0, 0.0, 1.0], atol=1e-6)
        dev.write_force(np.array([0.0, 0.0, 10.0]))                           # clamped to 2 N
        dev.read()
        np.testing.assert_allclose(firmware.applied(), [0.0, 0.0, 2.0], atol=1e-6)
        assert "echo_lag" not in dev.stats                                   # the echoed seq kept up
    np.testing.assert_allclose(firmware.applied(), 0.0)                       # close() zeroed it


def test_reference_hid_firmware_refuses_bad_reports_and_keeps_alive(firmware):
    firmware.ask("D")
    good = encode_force_report(7, [0.0, 0.0, 0.5])
    assert firmware.ask("F " + good.hex()).startswith("S ")
    assert bytes.fromhex(firmware.ask("R").split()[1])[2] == 7                 # echoes the seq applied
    bad = bytearray(good)
    bad[10] ^= 0x01                                                           # CRC no longer matches
    assert firmware.ask("F " + bytes(bad).hex()) == "X"
    assert firmware.ask("F " + encode_force_report(8, [float("nan"), 0.0, 0.0]).hex()) == "X"
    np.testing.assert_allclose(firmware.applied(), [0.0, 0.0, 0.5], atol=1e-6)  # unchanged
    firmware.ask("T 99000")
    np.testing.assert_allclose(firmware.applied(), [0.0, 0.0, 0.5], atol=1e-6)
    firmware.ask("T 2000")                                                    # 101 ms without a FORCE
    np.testing.assert_allclose(firmware.applied(), 0.0)
    status = bytes.fromhex(firmware.ask("R").split()[1])[3]
    assert status & 0x02                                                      # watchdog bit
    firmware.ask("F " + encode_force_report(9, [0.0, 0.0, 0.5]).hex())       # latched (rule 4): not applied
    np.testing.assert_allclose(firmware.applied(), 0.0)
    assert bytes.fromhex(firmware.ask("R").split()[1])[3] & 0x02
    firmware.ask("F " + encode_force_report(10, [0.0, 0.0, 0.0]).hex())      # zero releases the latch
    firmware.ask("F " + encode_force_report(11, [0.0, 0.0, 0.5]).hex())
    np.testing.assert_allclose(firmware.applied(), [0.0, 0.0, 0.5], atol=1e-6)
    assert not bytes.fromhex(firmware.ask("R").split()[1])[3] & 0x02


def test_driver_refuses_a_device_that_does_not_apply_forces(firmware):
    class Deaf(HostFirmware):
        def write(self, data):  # the host's reports never reach the firmware
            return len(bytes(data))

    deaf = Deaf.__new__(Deaf)
    deaf.__dict__.update(firmware.__dict__)
    dev = HidHapticDevice(0x1209, 0x0001, backend=deaf, timeout_ms=500)
    dev.open()
    try:
        with pytest.raises(ProtocolError, match="not applying forces"):
            for _ in range(10):
                dev.read()
                dev.write_force(np.array([0.0, 0.0, 0.5]))
    finally:
        dev.close()


TINYUSB_STUB = """
#pragma once
#include <stdint.h>
#include <string.h>
typedef enum { HID_REPORT_TYPE_INVALID = 0, HID_REPORT_TYPE_INPUT, HID_REPORT_TYPE_OUTPUT, HID_REPORT_TYPE_FEATURE } hid_report_type_t;
class Adafruit_USBD_HID {
 public:
  typedef uint16_t (*get_report_callback_t)(uint8_t, hid_report_type_t, uint8_t*, uint16_t);
  typedef void (*set_report_callback_t)(uint8_t, hid_report_type_t, uint8_t const*, uint16_t);
  void setPollInterval(uint8_t) {}
  void setReportDescriptor(uint8_t const*, uint16_t) {}
  void setReportCallback(get_report_callback_t, set_report_callback_t) {}
  bool begin() { return true; }
  bool ready() { return true; }
  bool sendReport(uint8_t, void const*, uint8_t) { return true; }
};
"""

ARDUINO_STUB = """
#pragma once
#include <math.h>
#include <stdint.h>
#include <stddef.h>
#define PI 3.14159265f
#define HIGH 1
#define LOW 0
#define OUTPUT 1
#define A0 14
inline void digitalWrite(uint8_t, int) {}
inline void analogWrite(uint8_t, int) {}
inline int analogRead(uint8_t) { return 512; }
inline void pinMode(uint8_t, int) {}
inline uint32_t micros() { return 0; }
"""


def test_tinyusb_sketch_compiles_against_a_stub(tmp_path):
    (tmp_path / "Arduino.h").write_text(ARDUINO_STUB)
    (tmp_path / "Adafruit_TinyUSB.h").write_text(TINYUSB_STUB)
    result = subprocess.run([CXX, "-std=c++11", "-fsyntax-only", "-Wall", "-I", str(tmp_path), "-I", FIRMWARE,
                             "-x", "c++", os.path.join(FIRMWARE, "hid_haptic.ino")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
