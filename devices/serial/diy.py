"""The open DIY serial protocol (spec: ``devices/PROTOCOL.md``) and its host driver.

Packets are ``type u8, seq u8, body...`` followed by a CRC-16/CCITT-FALSE (little-endian),
COBS-encoded and sent as ``00 <cobs> 00``.  The host sends HELLO, then FORCE (or POLL) each
servo tick; the device answers each with a STATE carrying the request's sequence number, and
drops its force when no valid host packet arrived for ``keepalive_ms``.

The codec functions (``encode_*`` / ``decode_*``) are pure and shared with the emulated
firmware (:mod:`devices.emulators.diy`); every decoder raises only
:class:`devices.base.ProtocolError`.
"""

from __future__ import annotations

import struct
import threading
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from devices.base import DeviceError, DeviceInfo, DeviceRejected, DeviceState, ProtocolError
from devices.description import Description, build_description
from devices.framing import (FrameSplitter, append_crc16, cobs_decode, cobs_encode, cobs_max_encoded,
                             STATUS_CLAMPED, STATUS_FAULT, STATUS_FORCE_ON, STATUS_WATCHDOG, device_cut_force,
                             pack_f32, strip_crc16, unpack_f32)
from devices.link import option_float
from devices.serial.base import SerialHapticDevice

__all__ = [
    "PROTOCOL_VERSION", "MAX_PACKET", "MSG", "Hello", "StateMsg", "encode_frame", "decode_packet",
    "encode_hello", "decode_hello", "encode_state", "decode_state", "decode_force",
    "DiySerialDevice", "STATUS_FORCE_ON", "STATUS_WATCHDOG", "STATUS_CLAMPED", "STATUS_FAULT",
]

PROTOCOL_VERSION = 1
#: largest packet (type + seq + body + CRC) before COBS, bytes
MAX_PACKET = 128
#: message type codes
MSG = {
    "HELLO": 0x01, "FORCE": 0x02, "POLL": 0x03, "KEEPALIVE": 0x04,
    "HELLO_REPLY": 0x81, "STATE": 0x82, "ERROR": 0x8E, "HEARTBEAT": 0x8F,
}
ERROR_CODES = {1: "bad CRC", 2: "unknown message type", 3: "bad length", 4: "unsupported version",
               5: "no HELLO yet (the device was reset or replugged; open the device again)"}

_HELLO = struct.Struct("<BBBHHffff3f3fB")  # version dof flags keepalive_ms rate_hz F K B b min max len
_STATE = struct.Struct("<I3f3fHB")          # t_us position velocity buttons status
NAME_MAX = 32
#: bytes between the delimiters of a STATE frame (COBS adds one byte to a packet under 254)
STATE_FRAME_LEN = 2 + _STATE.size + 2 + 1


#: the HELLO_REPLY body is a :class:`devices.description.Description`
Hello = Description


@dataclass(frozen=True)
class StateMsg:
    """A STATE body: device time (µs, wraps at 2**32), position m, velocity m/s or None, buttons, status."""

    t_us: int
    position_m: np.ndarray
    velocity_m_s: np.ndarray | None
    buttons: int
    status: int


# -- framing ---------------------------------------------------------------------------------
def encode_frame(msg_type: int, seq: int, body: bytes = b"") -> bytes:
    """One wire frame ``00 COBS(type seq body crc16) 00``."""
    packet = append_crc16(bytes([msg_type & 0xFF, seq & 0xFF]) + bytes(body))
    if len(packet) > MAX_PACKET:
        raise ValueError(f"packet of {len(packet)} bytes exceeds MAX_PACKET={MAX_PACKET}")
    return b"\x00" + cobs_encode(packet) + b"\x00"


def decode_packet(frame: bytes) -> tuple[int, int, bytes]:
    """``(type, seq, body)`` of one COBS frame (delimiters removed); raises ProtocolError."""
    packet = cobs_decode(frame)
    if len(packet) > MAX_PACKET:
        raise ProtocolError(f"packet of {len(packet)} bytes exceeds {MAX_PACKET}")
    payload = strip_crc16(packet)
    if len(payload) < 2:
        raise ProtocolError(f"packet of {len(payload)} bytes has no type and sequence number")
    return payload[0], payload[1], payload[2:]


def make_splitter() -> FrameSplitter:
    """A frame splitter sized for this protocol."""
    return FrameSplitter(cobs_max_encoded(MAX_PACKET))


# -- bodies ------------------------------------------------------------------------------------
def encode_hello(hello: Hello) -> bytes:
    name = hello.name.encode("utf-8")[:NAME_MAX]
    return _HELLO.pack(hello.version, hello.dof, 1 if hello.velocity_measured else 0,
                       hello.keepalive_ms, hello.rate_hz, *hello.floats, len(name)) + name


def decode_hello(body: bytes) -> Hello:
    """Decode and check a HELLO_REPLY body; raises ProtocolError naming the bad field."""
    if len(body) < _HELLO.size:
        raise ProtocolError(f"HELLO_REPLY body of {len(body)} bytes, need at least {_HELLO.size}")
    fields = _HELLO.unpack_from(body)
    version, dof, flags, keepalive_ms, rate_hz = fields[:5]
    floats = np.array(fields[5:15], dtype=np.float64)
    name_len = fields[15]
    if len(body) != _HELLO.size + name_len or name_len > NAME_MAX:
        raise ProtocolError(f"HELLO_REPLY name length {name_len} does not match the body "
                            f"({len(body) - _HELLO.size} bytes left, at most {NAME_MAX})")
    try:
        name = body[_HELLO.size:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"HELLO_REPLY name is not UTF-8: {exc}") from None
    return build_description("HELLO_REPLY", version, dof, flags, keepalive_ms, rate_hz, floats,
                             name or "DIY haptic device")


def encode_state(t_us: int, position_m, velocity_m_s, buttons: int, status: int) -> bytes:
    vel = [float("nan")] * 3 if velocity_m_s is None else list(velocity_m_s)
    return (struct.pack("<I", t_us & 0xFFFFFFFF) + pack_f32(position_m) + pack_f32(vel)
            + struct.pack("<HB", buttons & 0xFFFF, status & 0xFF))


def decode_state(body: bytes) -> StateMsg:
    """Decode a STATE body; raises ProtocolError on a wrong length or non-finite position."""
    if len(body) != _STATE.size:
        raise ProtocolError(f"STATE body of {len(body)} bytes, expected {_STATE.size}")
    (t_us,) = struct.unpack_from("<I", body)
    pos = unpack_f32(body[4:16], 3, "STATE position")
    vel = unpack_f32(body[16:28], 3, "STATE velocity", allow_nan=True)
    buttons, status = struct.unpack_from("<HB", body, 28)
    velocity = None if np.isnan(vel).any() else vel
    return StateMsg(t_us, pos, velocity, buttons, status)


def decode_force(body: bytes) -> np.ndarray:
    """Decode a FORCE body (3 float32 N); raises ProtocolError."""
    return unpack_f32(body, 3, "FORCE")


# -- host driver ---------------------------------------------------------------------------------
class DiySerialDevice(SerialHapticDevice):
    """Host side of the DIY protocol over a serial port.

    Parameters
    ----------
    port : str
        Serial port path.
    baud : int
        Line rate (USB CDC ignores it), default 1 000 000.
    timeout_ms : float
        Deadline for one answer, ms (default 100).
    handshake_timeout_s : float
        How long to repeat HELLO at open; covers the ~1.5 s an Arduino's bootloader needs
        after the port opens (default 2.5 s).
    retries : int
        Repeats of a request whose answer arrived corrupted (default 2).  A bad frame of the
        length of a STATE frame is taken for the damaged answer and the request is repeated
        (the firmware answers a repeated sequence number again without a new tick); other bad
        frames (line noise) are only counted.  A damaged answer after the last repeat, or more
        than ``max_bad_frames`` bad frames, raises ProtocolError.
    max_speed_m_s : float
        Encoder-glitch bound (default 2 m/s).
    max_bad_frames : int
        Bad frames tolerated while waiting for one answer (default 16).
    """

    device_name = "DIY device"
    option_owner = "a DIY serial device"

    def __init__(self, port: str, baud: Any = 1_000_000, timeout_ms: Any = 100.0,
                 handshake_timeout_s: Any = 2.5, retries: Any = 2, max_speed_m_s: Any = 2.0,
                 max_bad_frames: Any = 16, **unknown: Any) -> None:
        super().__init__(port, baud=baud, timeout_ms=timeout_ms, handshake_timeout_s=handshake_timeout_s,
                         retries=retries, max_speed_m_s=max_speed_m_s, unknown=unknown)
        self.max_bad_frames = int(option_float(max_bad_frames, "max_bad_frames"))
        self._splitter = make_splitter()
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._request = b""
        self._request_seq = -1
        self.last_status = 0
        self.hello: Hello | None = None

    # transport ----------------------------------------------------------------------------------
    def _next_seq(self) -> int:
        """The next request number, 1..255 (0 is never a request's: the firmware tags a frame
        it could not decode with 0, which must not match any request)."""
        with self._seq_lock:
            self._seq = self._seq % 255 + 1
            return self._seq

    def _send(self, msg_type: int, body: bytes = b"") -> None:
        seq = self._next_seq()
        self._request = encode_frame(msg_type, seq, body)
        self._request_seq = seq
        self._link.write(self._request)

    def _send_unsolicited_zero(self) -> None:
        self._link.write(encode_frame(MSG["FORCE"], self._next_seq(), pack_f32(np.zeros(3))))

    def _decode(self, data: bytes) -> Iterable[bytes]:
        return self._splitter.feed(data)

    def _reset_decoder(self) -> None:
        self._splitter.clear()

    # LinkDevice hooks ---------------------------------------------------------------------------
    def _connect(self) -> DeviceInfo:
        self._open_port()
        self._reset_device_clock()
        self.last_status = 0  # a new session (HELLO clears the firmware's cut latch): no cut seen yet
        last_error = ""
        for answer_by in self._greetings(lambda: self._send(MSG["HELLO"], bytes([PROTOCOL_VERSION]))):
            while True:
                frame = self._next_input(answer_by)
                if frame is None:
                    break
                try:
                    msg_type, seq, body = decode_packet(frame)
                    if msg_type == MSG["ERROR"] and seq == self._request_seq:
                        raise DeviceRejected(f"device refused HELLO: {_error_text(body)}")
                    if msg_type != MSG["HELLO_REPLY"] or seq != self._request_seq:
                        continue
                    hello = decode_hello(body)
                except ProtocolError as exc:
                    last_error = str(exc)
                    self.stats["bad_frames"] += 1
                    if isinstance(exc, DeviceRejected):
                        raise DeviceRejected(f"{self.label}: {last_error}") from None
                    continue
                if hello.version != PROTOCOL_VERSION:
                    raise ProtocolError(f"{self.label} speaks protocol version {hello.version}, "
                                        f"this host speaks {PROTOCOL_VERSION}")
                self.hello = hello
                return hello.to_info("DIY (palpation serial protocol v1)", {"port": self.port, "protocol": "diy"})
        hint = f" (last bad frame: {last_error})" if last_error else ""
        raise self._handshake_timeout("HELLO", "is it running the DIY firmware (assets/firmware/diy_haptic)? "
                                      "For a Haply Inverse3 use ?protocol=inverse3", hint)

    def _send_force(self, force_n: np.ndarray) -> None:
        self._send(MSG["FORCE"], pack_f32(force_n))

    def _send_poll(self) -> None:
        self._send(MSG["POLL"])

    def keepalive(self) -> None:
        """Keep the firmware's watchdog from dropping the force while the host is idle."""
        self._require_open()
        try:
            self._link.write(encode_frame(MSG["KEEPALIVE"], self._seq))
        except DeviceError as exc:
            self._fail(exc)
            raise

    def _receive_state(self, deadline: float) -> DeviceState:
        bad: list[str] = []
        resent = 0
        while True:
            frame = self._next_input(deadline)
            if frame is None:
                raise self._answer_timeout(f"no answer to request {self._request_seq}", bad, "corrupted")
            try:
                msg_type, seq, body = decode_packet(frame)
                if msg_type == MSG["STATE"]:
                    if seq != self._request_seq:
                        self.stats["stale_answers"] += 1
                        continue
                    state = decode_state(body)
                elif msg_type == MSG["ERROR"] and seq == self._request_seq:
                    raise DeviceRejected(f"device rejected request {seq}: {_error_text(body)}")
                elif msg_type in (MSG["HEARTBEAT"], MSG["HELLO_REPLY"], MSG["ERROR"]):
                    self.stats["skipped_frames"] += 1
                    continue
                else:
                    raise ProtocolError(f"unknown message type 0x{msg_type:02X}")
            except ProtocolError as exc:
                if isinstance(exc, DeviceRejected):
                    raise DeviceRejected(f"{self.label}: {exc}") from None
                self.stats["bad_frames"] += 1
                bad.append(str(exc))
                looks_like_answer = len(frame) == STATE_FRAME_LEN
                if len(bad) > self.max_bad_frames or (looks_like_answer and resent >= self.retries):
                    raise ProtocolError(f"{self.label}: {len(bad)} corrupted frame(s) while waiting for "
                                        f"the answer to request {self._request_seq}; last: {bad[-1]}") from None
                if looks_like_answer:
                    resent += 1
                    self._link.write(self._request)
                continue
            cut = device_cut_force(state.status, self.last_status)
            self.last_status = state.status
            return DeviceState(t_s=self._device_time(state.t_us), position_m=state.position_m,
                               velocity_m_s=state.velocity_m_s, buttons=state.buttons, force_cut=cut)


def _error_text(body: bytes) -> str:
    code = body[0] if body else 0
    return ERROR_CODES.get(code, f"error code {code}")
