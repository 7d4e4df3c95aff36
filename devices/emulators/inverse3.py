"""Emulated Haply Inverse3 firmware (wire format in :mod:`devices.serial.inverse3`).

It reports positions in the device's own base frame and handedness, so the driver's frame
conversion is exercised, and it can interleave the ``BA 02 02 xx xx`` heartbeats of newer
firmware.  It has **no keep-alive**: nothing public says that an Inverse3 drops its force when
the host goes silent, so the emulator does not invent it -- the last force stays on until the
host sends another (the risk is stated in ``assets/docs/safety.md``; the host's own deadline,
:mod:`palpation.deadline`, and the parent's zero after a SIGKILL are what protect there).
``keepalive_ms`` is accepted only to study what a keep-alive would change (default ``None``).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from devices.base import load_profile
from devices.emulators.firmware import FirmwareCore, ScriptedMechanism
from devices.framing import pack_f32
from devices.serial.inverse3 import (CONFIG, FORCE, HANDEDNESS, HEARTBEAT, LEFT_HANDED, NATIVE_CENTRE_M,
                                     RIGHT_HANDED, STATE, WAKEUP, encode_device_id, frame_matrix,
                                     project_to_native)

__all__ = ["Inverse3Firmware", "inverse3_emulator"]


class Inverse3Firmware:
    """The device side of the Inverse3 serial protocol."""

    def __init__(self, core: FirmwareCore, handedness: int = RIGHT_HANDED, device_id: int = 0x1234,
                 centre_m=NATIVE_CENTRE_M) -> None:
        self.core = core
        self.handedness = handedness
        self.device_id = device_id
        self.centre_m = centre_m
        self._buf = bytearray()
        self.answers_handedness = True
        self.reset()

    def reset(self) -> None:
        self.awake = False
        self._buf.clear()

    def heartbeat(self) -> bytes:
        return bytes([HEARTBEAT, 0x02, 0x02]) + struct.pack("<H", self.core.answers & 0xFFFF)

    def corrupt(self, answer: bytes, rng: np.random.Generator) -> bytes:
        """Flip the exponent of the first float: the value becomes absurd (or a stray header)."""
        data = bytearray(answer)
        if len(data) >= 5:
            data[4] ^= 0x7F
        return bytes(data)

    def _state(self) -> bytes:
        state = self.core.sample()
        native = project_to_native(state.position_m, self.handedness, self.centre_m)
        vel = np.zeros(3) if state.velocity_m_s is None else frame_matrix(self.handedness) @ state.velocity_m_s
        return bytes([STATE]) + pack_f32(native) + pack_f32(vel)

    def feed(self, data: bytes, now: float) -> list[bytes]:
        self._buf += data
        out: list[bytes] = []
        buf = self._buf
        while buf:
            head = buf[0]
            if head == WAKEUP:
                del buf[:1]
                self.core.host_seen(now)
                if not self.core.faults.no_handshake:
                    self.awake = True
                    self.core.zero_force()
                    out.append(encode_device_id(self.device_id, 3, 1, 7, bytes(range(16))))
            elif head == FORCE:
                if len(buf) < 13:
                    break
                with np.errstate(invalid="ignore"):  # a signalling NaN from the wire: refused just below
                    force_native = np.frombuffer(bytes(buf[1:13]), dtype="<f4").astype(np.float64)
                del buf[:13]
                if not self.awake or not np.all(np.isfinite(force_native)):
                    continue
                self.core.host_seen(now)
                self.core.command_force(frame_matrix(self.handedness) @ force_native)
                out.append(self._state())
            elif head == CONFIG:
                if len(buf) < 3:
                    break
                if buf[1] == HANDEDNESS and buf[2] == 0x01:
                    if len(buf) < 4:
                        break
                    if buf[3] in (LEFT_HANDED, RIGHT_HANDED):
                        self.handedness = buf[3]
                    del buf[:4]
                else:
                    del buf[:3]
                if self.awake and self.answers_handedness:
                    out.append(bytes([CONFIG, HANDEDNESS, self.handedness]))
            else:
                del buf[:1]
        return out


def inverse3_emulator(mechanism=None, handedness: int = RIGHT_HANDED, keepalive_ms: int | None = None,
                      link_path=None, answers_handedness: bool = True):
    """A ready (not started) :class:`~devices.emulators.pty.PtyEmulator` of an Inverse3.

    ``keepalive_ms=None`` (default): no keep-alive, as nothing public documents one.
    ``answers_handedness=False``: a device that answers only the public wake-up and the
    force/state exchange (the handedness request ``0E E3 ...`` is this project's guess).
    """
    from devices.emulators.pty import PtyEmulator

    info = load_profile("inverse3")
    core = FirmwareCore(mechanism if mechanism is not None else ScriptedMechanism(info), info,
                        keepalive_s=math.inf if keepalive_ms is None else keepalive_ms / 1e3)
    firmware = Inverse3Firmware(core, handedness)
    firmware.answers_handedness = bool(answers_handedness)
    return PtyEmulator(firmware, link_path=link_path)
