"""Emulated firmware of a DIY device speaking ``devices/PROTOCOL.md`` (what the sketch in
``assets/firmware/diy_haptic`` does on a board, here in Python behind a pty)."""

from __future__ import annotations

import numpy as np

from devices.base import DeviceInfo, ProtocolError, load_profile
from devices.emulators.firmware import FirmwareCore, ScriptedMechanism
from devices.serial.diy import (MSG, PROTOCOL_VERSION, Hello, decode_force, decode_packet, encode_frame,
                                encode_hello, encode_state, make_splitter)

__all__ = ["DiyFirmware", "diy_emulator", "hello_for"]

ERR_CRC, ERR_TYPE, ERR_LENGTH, ERR_VERSION, ERR_NO_HELLO = 1, 2, 3, 4, 5


def hello_for(info: DeviceInfo, keepalive_ms: int = 100, velocity_measured: bool = True) -> Hello:
    """The HELLO_REPLY a device described by ``info`` sends."""
    return Hello.from_info(info, PROTOCOL_VERSION, keepalive_ms, velocity_measured)


class DiyFirmware:
    """The device side of the DIY protocol (see ``devices/PROTOCOL.md``)."""

    def __init__(self, core: FirmwareCore, hello: Hello) -> None:
        self.core = core
        self.hello = hello
        self._hello_body = encode_hello(hello)
        self._splitter = make_splitter()
        self.reset()

    def reset(self) -> None:
        self.greeted = False
        self._last_key: tuple[int, int] | None = None
        self._last_answer = b""
        self._splitter.clear()

    def heartbeat(self) -> bytes:
        return encode_frame(MSG["HEARTBEAT"], 0, int(self.core.answers).to_bytes(4, "little"))

    def corrupt(self, answer: bytes, rng: np.random.Generator) -> bytes:
        data = bytearray(answer)
        i = int(rng.integers(2, max(3, len(data) - 2)))
        data[i] = (data[i] ^ 0x5A) or 0x01
        return bytes(data)

    def _state(self, seq: int) -> bytes:
        state = self.core.sample()
        t_us = int(round(state.t_s * 1e6))
        return encode_frame(MSG["STATE"], seq, encode_state(t_us, state.position_m, state.velocity_m_s,
                                                            state.buttons, self.core.status_bits()))

    def _error(self, seq: int, code: int) -> bytes:
        return encode_frame(MSG["ERROR"], seq, bytes([code]))

    def feed(self, data: bytes, now: float) -> list[bytes]:
        out: list[bytes] = []
        for frame in self._splitter.feed(data):
            try:
                msg_type, seq, body = decode_packet(frame)
            except ProtocolError:
                out.append(self._error(0, ERR_CRC))
                continue
            self.core.host_seen(now)
            answer = self._handle(msg_type, seq, body)
            if answer:
                out.append(answer)
        return out

    def _handle(self, msg_type: int, seq: int, body: bytes) -> bytes:
        if msg_type == MSG["HELLO"]:
            if self.core.faults.no_handshake:
                return b""
            if not body or body[0] != PROTOCOL_VERSION:
                return self._error(seq, ERR_VERSION)
            self.greeted = True
            self.core.start_session()
            return encode_frame(MSG["HELLO_REPLY"], seq, self._hello_body)
        if msg_type == MSG["KEEPALIVE"]:
            return b""
        if msg_type not in (MSG["FORCE"], MSG["POLL"]):
            return self._error(seq, ERR_TYPE)
        if not self.greeted:
            return self._error(seq, ERR_NO_HELLO)
        if self._last_key == (msg_type, seq):       # a repeated request: same answer, no new tick
            return self._last_answer
        if msg_type == MSG["FORCE"]:
            try:
                force = decode_force(body)
            except ProtocolError:
                return self._error(seq, ERR_LENGTH)
            self.core.command_force(force)
        elif body:
            return self._error(seq, ERR_LENGTH)
        answer = self._state(seq)
        self._last_key, self._last_answer = (msg_type, seq), answer
        return answer


def diy_emulator(mechanism=None, info: DeviceInfo | None = None, keepalive_ms: int = 100,
                 link_path=None):
    """A ready (not started) :class:`~devices.emulators.pty.PtyEmulator` of a DIY device.

    ``info`` defaults to the ``sim`` profile renamed "DIY emulator"; ``mechanism`` to a
    :class:`~devices.emulators.firmware.ScriptedMechanism` in that workspace.
    """
    from devices.emulators.pty import PtyEmulator

    if info is None:
        base = load_profile("sim")
        info = DeviceInfo(**{**base.__dict__, "name": "DIY emulator"})
    core = FirmwareCore(mechanism if mechanism is not None else ScriptedMechanism(info), info,
                        keepalive_s=keepalive_ms / 1e3)
    return PtyEmulator(DiyFirmware(core, hello_for(info, keepalive_ms)), link_path=link_path)
