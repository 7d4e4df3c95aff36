"""The reference firmware in assets/firmware/diy_haptic: its protocol core, built for the PC
with g++, talks to the Python driver over a pty; the sketch compiles against an Arduino stub.

Skipped (with the reason) where no C++ compiler is installed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
import time
import tty

import numpy as np
import pytest

from assets import asset_path
from devices.serial.diy import STATUS_WATCHDOG, DiySerialDevice

CXX = shutil.which("g++") or shutil.which("clang++")
pytestmark = pytest.mark.skipif(CXX is None, reason="no C++ compiler (g++/clang++) to build the firmware")
FIRMWARE = asset_path("firmware", "diy_haptic")

ARDUINO_STUB = """
#pragma once
#include <math.h>
#include <stdint.h>
#include <stddef.h>
#define PI 3.14159265f
#define HIGH 1
#define LOW 0
#define INPUT_PULLUP 2
#define OUTPUT 1
#define CHANGE 3
inline int digitalRead(uint8_t) { return 0; }
inline void digitalWrite(uint8_t, int) {}
inline void analogWrite(uint8_t, int) {}
inline void pinMode(uint8_t, int) {}
inline int digitalPinToInterrupt(uint8_t p) { return p; }
inline void attachInterrupt(int, void (*)(), int) {}
inline void noInterrupts() {}
inline void interrupts() {}
inline uint32_t micros() { return 0; }
struct SerialStub { void begin(long) {} int available() { return 0; } int read() { return -1; }
                    size_t write(const uint8_t*, size_t n) { return n; } };
static SerialStub Serial;
"""


def build_host(firmware_dir: str, out) -> str:
    """Build ``firmware_dir/host_main.cpp`` (a firmware's protocol core for the PC) into ``out``."""
    subprocess.run([CXX, "-O2", "-std=c++11", "-Wall", "-Werror", "-o", str(out), os.path.join(firmware_dir, "host_main.cpp")],
                   check=True, capture_output=True, timeout=120)
    return out


@pytest.fixture(scope="module")
def host_firmware(tmp_path_factory):
    return build_host(FIRMWARE, tmp_path_factory.mktemp("fw") / "diy_host")


class FirmwareProcess:
    """The host build on a pty; ``forces`` collects what it reports applying."""

    def __init__(self, binary, keepalive_ms=1000):
        self.master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(self.master)
        self.port = os.ttyname(slave)
        self._slave = slave
        self.proc = subprocess.Popen([str(binary), str(keepalive_ms)], stdin=self.master, stdout=self.master,
                                     stderr=subprocess.PIPE, text=True)
        self.forces = [np.zeros(3)]
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stderr:
            if line.startswith("force"):
                self.forces.append(np.array([float(v) for v in line.split()[1:]]))

    def wait_force(self, expected, timeout=2.0, ever=False):
        """Whether the applied force is (``ever``: was at some point) ``expected``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            seen = self.forces if ever else self.forces[-1:]
            if any(np.allclose(f, expected, atol=1e-6) for f in seen):
                return True
            time.sleep(0.01)
        return False

    def close(self):
        self.proc.kill()
        self.proc.wait()
        os.close(self.master)
        os.close(self._slave)


def test_reference_firmware_shakes_hands_applies_force_and_survives_garbage(host_firmware):
    fw = FirmwareProcess(host_firmware)
    try:
        with DiySerialDevice(fw.port, timeout_ms=500) as dev:
            assert dev.info.name == "DIY host build" and dev.info.max_force_n == 2.0
            dev.read()
            dev.write_force([0.0, 0.0, 1.0])
            state = dev.read()
            assert state.position_m[2] == pytest.approx(1.0 / 400.0, rel=1e-5)    # spring of 400 N/m
            assert fw.wait_force([0.0, 0.0, 1.0])
            dev.write_force([0.0, 0.0, 10.0])                                      # clamped to 2 N
            dev.read()
            assert fw.wait_force([0.0, 0.0, 2.0])
            dev._link.write(bytes(range(1, 200)) + b"\x00\x07\x07\x07\x00")        # noise on the line
            dev._link.write(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes())
            for _ in range(5):
                dev.read()
                dev.write_force([0.0, 0.0, 0.5])
            dev.read()
        assert fw.wait_force([0.0, 0.0, 0.0])                                      # close() zeroed it
    finally:
        fw.close()


def test_reference_firmware_keepalive_drops_force(host_firmware):
    fw = FirmwareProcess(host_firmware, keepalive_ms=150)
    try:
        with DiySerialDevice(fw.port, timeout_ms=500) as dev:
            dev.read()
            dev.write_force([0.5, 0.0, 0.0])
            dev.read()
            assert fw.wait_force([0.5, 0.0, 0.0], ever=True)
            time.sleep(0.6)
            assert fw.wait_force([0.0, 0.0, 0.0], timeout=0.5)
            dev.read()
            assert dev.last_status & STATUS_WATCHDOG
            dev.write_force([0.5, 0.0, 0.0])            # the cut is latched (PROTOCOL.md rule 4):
            dev.read()                                  # a push is answered, not applied
            assert dev.last_status & STATUS_WATCHDOG
            assert fw.wait_force([0.0, 0.0, 0.0], timeout=0.2) and not fw.wait_force([0.5, 0.0, 0.0], timeout=0.2)
            dev.write_force([0.0, 0.0, 0.0])            # zero releases it; then forces apply again
            dev.read()
            dev.write_force([0.5, 0.0, 0.0])
            dev.read()
            assert fw.wait_force([0.5, 0.0, 0.0]) and not dev.last_status & STATUS_WATCHDOG
    finally:
        fw.close()


def test_arduino_sketch_compiles_against_a_stub(tmp_path):
    (tmp_path / "Arduino.h").write_text(ARDUINO_STUB)
    result = subprocess.run([CXX, "-std=c++11", "-fsyntax-only", "-Wall", "-I", str(tmp_path), "-I", FIRMWARE,
                             "-x", "c++", os.path.join(FIRMWARE, "diy_haptic.ino")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


QUADRATURE_STUB = ARDUINO_STUB.replace(
    "inline int digitalRead(uint8_t) { return 0; }", "static int pin_level[64];\n"
    "inline int digitalRead(uint8_t p) { return pin_level[p]; }").replace(
    "inline void attachInterrupt(int, void (*)(), int) {}",
    "static void (*pin_isr[64])();\ninline void attachInterrupt(int irq, void (*f)(), int) { pin_isr[irq] = f; }")

QUADRATURE_HARNESS = r"""
#include "diy_haptic.ino"
#include <stdio.h>
// Drive encoder k through `cycles` quadrature cycles (4 edges each), one pin change at a time,
// calling the interrupt attached to the pin that changed, as the hardware would.
static void turn(int k, long cycles) {
  static const int seq[4][2] = {{0, 0}, {0, 1}, {1, 1}, {1, 0}};  // (A, B), B leads: counts up
  static int phase[2] = {0, 0};
  long steps = 4 * (cycles < 0 ? -cycles : cycles);
  for (long s = 0; s < steps; ++s) {
    int next = (phase[k] + (cycles > 0 ? 1 : 3)) % 4;
    int pin = seq[next][0] != seq[phase[k]][0] ? ENC_A[k] : ENC_B[k];
    pin_level[ENC_A[k]] = seq[next][0];
    pin_level[ENC_B[k]] = seq[next][1];
    phase[k] = next;
    if (pin_isr[pin]) pin_isr[pin]();
  }
}
int main() {
  setup();
  turn(0, 5000);    // one motor revolution: 500 lines x gear 10
  turn(1, -1250);   // a quarter revolution backwards
  update_kinematics();
  printf("%ld %ld %.6f %.6f\n", counts[0], counts[1], theta[0] - THETA0_RAD[0], theta[1] - THETA0_RAD[1]);
  return 0;
}
"""


def test_sketch_decodes_quadrature_4x(tmp_path):
    """The sketch against a quadrature stub: one motor revolution is COUNTS_PER_REV counts and
    2 pi of joint angle (2x decoding, the old sketch's, gave half of each)."""
    (tmp_path / "Arduino.h").write_text(QUADRATURE_STUB)
    (tmp_path / "harness.cpp").write_text(QUADRATURE_HARNESS)
    binary = tmp_path / "quadrature"
    subprocess.run([CXX, "-std=c++11", "-Wall", "-I", str(tmp_path), "-I", FIRMWARE, "-o", str(binary),
                    str(tmp_path / "harness.cpp")], check=True, capture_output=True, timeout=120)
    out = subprocess.run([str(binary)], capture_output=True, text=True, timeout=30, check=True).stdout.split()
    counts0, counts1, dtheta0, dtheta1 = int(out[0]), int(out[1]), float(out[2]), float(out[3])
    assert counts0 == 20000 and counts1 == -5000
    assert dtheta0 == pytest.approx(2 * np.pi, abs=1e-4) and dtheta1 == pytest.approx(-np.pi / 2, abs=1e-4)
