"""Byte-level helpers shared by the wire protocols: CRC-16, COBS, delimited frame splitting.

Everything here is pure (bytes in, bytes out) so each piece can be tested and fuzzed alone.
Decoders raise :class:`devices.base.ProtocolError` and nothing else on bad input.

* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0): the check value of
  ``b"123456789"`` is 0x29B1.  Computed by :func:`binascii.crc_hqx`.
* COBS (Cheshire & Baker, "Consistent Overhead Byte Stuffing", IEEE/ACM ToN 1999): a packet
  of n bytes becomes at most n + ceil(n/254) + 1 bytes with no zero byte, so 0x00 can delimit
  frames and a receiver resynchronises at the next 0x00 after any corruption.
"""

from __future__ import annotations

import binascii
import struct
from typing import Iterable

import numpy as np

from devices.base import ProtocolError

__all__ = [
    "crc16",
    "append_crc16",
    "strip_crc16",
    "cobs_encode",
    "cobs_decode",
    "FrameSplitter",
    "pack_f32",
    "unpack_f32",
    "cobs_max_encoded",
    "STATUS_FORCE_ON",
    "STATUS_WATCHDOG",
    "STATUS_CLAMPED",
    "STATUS_FAULT",
    "device_cut_force",
]

#: status bits of the DIY serial STATE frame and the HID STATE report (one firmware enum):
#: force on, the firmware's keep-alive watchdog cut the force, the last command was clamped, fault
STATUS_FORCE_ON, STATUS_WATCHDOG, STATUS_CLAMPED, STATUS_FAULT = 0x01, 0x02, 0x04, 0x08


def device_cut_force(status: int, previous_status: int) -> bool:
    """Whether a STATE's ``status`` says the firmware's watchdog cut the force since ``previous_status``.

    The firmware sets :data:`STATUS_WATCHDOG` when the host's commands stopped for longer than
    its keep-alive and it zeroed the motors; the bit stays set until the next force command.
    Only the rising edge counts, so one cut is reported once.
    """
    return bool(status & STATUS_WATCHDOG) and not previous_status & STATUS_WATCHDOG


def crc16(data: bytes, init: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (0..0xFFFF)."""
    return binascii.crc_hqx(bytes(data), init)


def append_crc16(packet: bytes) -> bytes:
    """``packet`` followed by its CRC-16, little-endian (2 bytes)."""
    return bytes(packet) + struct.pack("<H", crc16(packet))


def strip_crc16(packet: bytes, what: str = "packet") -> bytes:
    """Check and remove the trailing little-endian CRC-16 of ``packet``.

    Raises
    ------
    ProtocolError
        When the packet is shorter than 3 bytes or its CRC does not match.
    """
    if len(packet) < 3:
        raise ProtocolError(f"{what} too short for a CRC-16: {len(packet)} bytes")
    body, (sent,) = packet[:-2], struct.unpack("<H", packet[-2:])
    got = crc16(body)
    if got != sent:
        raise ProtocolError(f"{what} CRC-16 mismatch: sent 0x{sent:04X}, computed 0x{got:04X}")
    return bytes(body)


def cobs_encode(packet: bytes) -> bytes:
    """COBS-encode ``packet`` (no trailing delimiter; the caller appends 0x00)."""
    out = bytearray()
    block = bytearray()
    for byte in packet:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(encoded: bytes) -> bytes:
    """Decode one COBS block (without its 0x00 delimiter).

    Raises
    ------
    ProtocolError
        On an empty block, a zero byte inside it, or a code byte that runs past its end.
    """
    if not encoded:
        raise ProtocolError("empty COBS frame")
    out = bytearray()
    i, n = 0, len(encoded)
    while i < n:
        code = encoded[i]
        if code == 0:
            raise ProtocolError(f"zero byte inside a COBS frame at offset {i}")
        end = i + code
        if end > n:
            raise ProtocolError(f"COBS code {code} at offset {i} runs past the frame end ({n} bytes)")
        chunk = encoded[i + 1:end]
        if 0 in chunk:
            raise ProtocolError(f"zero byte inside a COBS frame near offset {i}")
        out += chunk
        i = end
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


class FrameSplitter:
    """Cut a byte stream into 0x00-delimited frames, dropping over-long ones.

    ``feed(data)`` returns the complete frames (without delimiter) that ``data`` finished.
    Bytes of a frame longer than ``max_frame`` are discarded up to the next delimiter and
    counted in :attr:`dropped_bytes`, so a stream of garbage with no 0x00 cannot grow memory.
    Empty frames (two delimiters in a row, or a leading delimiter) are skipped: a sender may
    emit 0x00 at any time to flush the receiver.
    """

    def __init__(self, max_frame: int) -> None:
        if max_frame < 1:
            raise ValueError(f"max_frame must be positive, got {max_frame!r}")
        self.max_frame = int(max_frame)
        self._buf = bytearray()
        self._overflow = False
        self.dropped_bytes = 0

    def clear(self) -> None:
        """Forget any partial frame (after a resynchronisation)."""
        self.dropped_bytes += len(self._buf)
        self._buf.clear()
        self._overflow = False

    def feed(self, data: Iterable[int] | bytes) -> list[bytes]:
        frames: list[bytes] = []
        data = bytes(data)
        start = 0
        while True:
            stop = data.find(b"\x00", start)
            piece = data[start:] if stop < 0 else data[start:stop]
            if not self._overflow:
                self._buf += piece
                if len(self._buf) > self.max_frame:
                    self.dropped_bytes += len(self._buf)
                    self._buf.clear()
                    self._overflow = True
            else:
                self.dropped_bytes += len(piece)
            if stop < 0:
                return frames
            if not self._overflow and self._buf:
                frames.append(bytes(self._buf))
            self._buf.clear()
            self._overflow = False
            start = stop + 1


def pack_f32(values: Iterable[float]) -> bytes:
    """Little-endian IEEE-754 float32s."""
    arr = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype="<f4")
    return arr.tobytes()


def unpack_f32(data: bytes, count: int, what: str, allow_nan: bool = False) -> np.ndarray:
    """``count`` little-endian float32 from ``data`` as float64, checked finite.

    ``allow_nan`` lets NaN through (a "not measured" marker) but never infinity.

    Raises
    ------
    ProtocolError
        When ``data`` has the wrong length or holds a non-finite value.
    """
    if len(data) != 4 * count:
        raise ProtocolError(f"{what}: expected {4 * count} bytes of float32, got {len(data)}")
    with np.errstate(invalid="ignore"):     # signalling NaNs warn on the cast
        arr = np.frombuffer(data, dtype="<f4").astype(np.float64)
    bad = np.isinf(arr) if allow_nan else ~np.isfinite(arr)
    if bad.any():
        raise ProtocolError(f"{what}: non-finite value {arr[bad][0]!r}")
    return arr


def cobs_max_encoded(n: int) -> int:
    """Largest COBS encoding of an ``n``-byte packet (without delimiter)."""
    return n + n // 254 + 1

