"""Framing and codecs: known values, round trips, and random bytes into every decoder."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices import hid as hidp
from devices.serial import diy
from devices.base import ProtocolError
from devices.framing import (FrameSplitter, append_crc16, cobs_decode, cobs_encode, cobs_max_encoded, crc16,
                             strip_crc16)
from devices.serial.inverse3 import Inverse3Parser

FUZZ = settings(max_examples=300, deadline=None)


def test_crc16_ccitt_false_check_value():
    assert crc16(b"123456789") == 0x29B1


def test_strip_crc16_detects_a_flipped_bit():
    packet = append_crc16(b"\x82\x07hello")
    assert strip_crc16(packet) == b"\x82\x07hello"
    damaged = bytearray(packet)
    damaged[3] ^= 0x01
    with pytest.raises(ProtocolError, match="CRC"):
        strip_crc16(bytes(damaged))


@given(st.binary(max_size=700))
def test_cobs_round_trip_has_no_zero_and_bounded_overhead(data):
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert len(encoded) <= cobs_max_encoded(len(data))
    assert cobs_decode(encoded) == data


def test_cobs_known_vectors():
    # from Cheshire & Baker's paper / the Wikipedia table
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255)) + b"\x01"


def test_splitter_resynchronises_at_the_next_delimiter_and_bounds_memory():
    sp = FrameSplitter(max_frame=8)
    assert sp.feed(b"abc") == []
    assert sp.feed(b"d\x00ef\x00\x00") == [b"abcd", b"ef"]
    assert sp.feed(b"x" * 100) == []           # over-long: dropped, not buffered
    assert sp.feed(b"\x00ok\x00") == [b"ok"]
    assert sp.dropped_bytes >= 100


def test_diy_frame_round_trip_and_state_codec():
    body = diy.encode_state(123456, [0.01, -0.02, 0.03], None, 0x5, diy.STATUS_FORCE_ON)
    frame = diy.encode_frame(diy.MSG["STATE"], 42, body)
    assert frame[0] == 0 and frame[-1] == 0 and 0 not in frame[1:-1]
    assert len(frame) - 2 == diy.STATE_FRAME_LEN
    msg_type, seq, got = diy.decode_packet(frame[1:-1])
    assert (msg_type, seq) == (diy.MSG["STATE"], 42)
    state = diy.decode_state(got)
    assert state.t_us == 123456 and state.buttons == 5 and state.velocity_m_s is None
    np.testing.assert_allclose(state.position_m, [0.01, -0.02, 0.03], rtol=1e-6)


def test_diy_hello_codec_checks_fields():
    hello = diy.Hello(1, 3, True, 100, 1000, 3.3, 2000.0, 5.0, 1.0, (-0.05,) * 3, (0.05,) * 3, "pantograph")
    back = diy.decode_hello(diy.encode_hello(hello))
    assert back.name == "pantograph" and back.dof == 3 and back.keepalive_ms == 100
    bad = diy.encode_hello(diy.Hello(1, 4, True, 100, 1000, 3.3, 2000.0, 5.0, 1.0, (-0.05,) * 3, (0.05,) * 3, "x"))
    with pytest.raises(ProtocolError, match="dof"):
        diy.decode_hello(bad)
    inverted = diy.encode_hello(diy.Hello(1, 3, True, 100, 1000, 3.3, 2000.0, 5.0, 1.0, (0.05,) * 3, (-0.05,) * 3, "x"))
    with pytest.raises(ProtocolError, match="workspace"):
        diy.decode_hello(inverted)


def test_hid_reports_round_trip_and_reject_bad_crc():
    report = hidp.encode_state_report(7, 3, 1, 2, 999, [0.01, 0.0, -0.01], [0.1, 0.2, 0.3])
    assert len(report) == hidp.REPORT_SIZE
    counter, force_seq, status, buttons, t_us, pos, vel = hidp.decode_state_report(list(report))
    assert (counter, force_seq, status, buttons, t_us) == (7, 3, 1, 2, 999)
    np.testing.assert_allclose(vel, [0.1, 0.2, 0.3], rtol=1e-6)
    damaged = bytearray(report)
    damaged[20] ^= 0x10
    with pytest.raises(ProtocolError, match="CRC"):
        hidp.decode_state_report(bytes(damaged))
    seq, flags, force = hidp.decode_force_report(hidp.encode_force_report(9, [0.0, 0.5, 1.0]))
    assert seq == 9 and flags == 0 and force.tolist() == [0.0, 0.5, 1.0]


def test_inverse3_parser_resynchronises_on_stray_bytes_and_heartbeats():
    state = bytes([0x2B]) + struct.pack("<6f", 0.01, -0.15, 0.12, 0.0, 0.0, 0.0)
    stream = b"\x99\x2b\x00\xff" + bytes([0xBA, 2, 2, 7, 0]) + state + bytes([0xBA, 2, 2, 8, 0]) + state
    parser = Inverse3Parser()
    kinds = [m[0] for m in parser.feed(stream[:10])] + [m[0] for m in parser.feed(stream[10:])]
    assert kinds.count("state") == 2
    assert parser.heartbeats == 2


# -- fuzz: random bytes into every decoder; only ProtocolError may come out --------------------
@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_cobs_decode(data):
    try:
        cobs_decode(data)
    except ProtocolError:
        pass


@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_diy_packet_and_bodies(data):
    for decoder in (diy.decode_packet, diy.decode_hello, diy.decode_state, diy.decode_force,
                    lambda d: strip_crc16(d)):
        try:
            decoder(data)
        except ProtocolError:
            pass


@FUZZ
@given(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=120))
def test_fuzz_diy_valid_frames_with_random_bodies(msg_type, seq, body):
    """Frames with a good CRC but random content reach the body decoders."""
    try:
        frame = diy.encode_frame(msg_type, seq, body)
    except ValueError:
        return
    t, s, b = diy.decode_packet(frame[1:-1])
    assert (t, s, b) == (msg_type, seq, body)
    for decoder in (diy.decode_hello, diy.decode_state, diy.decode_force):
        try:
            decoder(b)
        except ProtocolError:
            pass


@FUZZ
@given(st.lists(st.binary(max_size=80), max_size=8))
def test_fuzz_frame_splitter_and_inverse3_parser(chunks):
    sp = FrameSplitter(diy.MAX_PACKET * 2)
    parser = Inverse3Parser()
    for chunk in chunks:
        for frame in sp.feed(chunk):
            assert 0 not in frame and len(frame) <= diy.MAX_PACKET * 2
            try:
                diy.decode_packet(frame)
            except ProtocolError:
                pass
        for kind, _ in parser.feed(chunk):
            assert kind in ("state", "device_id", "handedness", "invalid")


@FUZZ
@given(st.binary(min_size=0, max_size=80))
def test_fuzz_hid_report_decoders(data):
    for decoder in (hidp.decode_state_report, hidp.decode_force_report, hidp.decode_description):
        try:
            decoder(data)
        except ProtocolError:
            pass


@FUZZ
@given(st.binary(min_size=62, max_size=62))
def test_fuzz_hid_reports_with_valid_crc(body):
    """Reports that pass the CRC but carry random fields."""
    for report_id, decoder in ((1, hidp.decode_state_report), (2, hidp.decode_force_report),
                               (3, hidp.decode_description)):
        report = append_crc16(bytes([report_id]) + body[1:])
        try:
            decoder(report)
        except ProtocolError:
            pass


def test_protocol_spec_example_frame_is_what_the_driver_sends():
    """devices/PROTOCOL.md section 1.9 and the encoder agree byte for byte."""
    from pathlib import Path

    spec = (Path(diy.__file__).parents[1] / "PROTOCOL.md").read_text(encoding="utf-8")
    line = next(ln for ln in spec.splitlines() if ln.startswith("00 03 02 05"))
    expected = bytes(int(b, 16) for b in line.split())
    assert diy.encode_frame(diy.MSG["FORCE"], 5, struct.pack("<3f", 0.0, 0.0, 1.0)) == expected
    assert "### 1.6 STATE body (31 bytes)" in spec and diy._STATE.size == 31
    assert "HELLO_REPLY body (48 + name bytes)" in spec and diy._HELLO.size == 48


@FUZZ
@given(st.lists(st.binary(max_size=60), max_size=6))
def test_fuzz_emulated_firmware_decoders_never_raise(chunks):
    """The device side decodes host bytes too: noise must never crash the firmware."""
    from devices.base import load_profile
    from devices.emulators.diy import DiyFirmware, hello_for
    from devices.emulators.firmware import FirmwareCore, ScriptedMechanism
    from devices.emulators.hid import hid_emulator
    from devices.emulators.inverse3 import Inverse3Firmware

    def core(name):
        info = load_profile(name)
        return FirmwareCore(ScriptedMechanism(info), info)

    diy_fw = DiyFirmware(core("sim"), hello_for(load_profile("sim")))
    inv_fw = Inverse3Firmware(core("inverse3"))
    _, hid_fw = hid_emulator()
    for chunk in chunks:
        for frame in diy_fw.feed(chunk, 0.0) + inv_fw.feed(chunk, 0.0):
            assert isinstance(frame, bytes)
        hid_fw.host_write(chunk)


def test_inverse3_parser_recovers_every_state_behind_random_noise():
    """2000 seeded trials: 40 random bytes, then a real state frame; the state must come out
    exactly once and unchanged (the protocol has no checksum: this is what the header
    resynchronisation and the look-ahead buy)."""
    from devices.serial.inverse3 import HEARTBEAT, STATE

    rng = np.random.default_rng(6)
    truth = (0.01, -0.15, 0.12, 0.05, 0.0, -0.02)
    frame = bytes([STATE]) + struct.pack("<6f", *truth)
    for _ in range(2000):
        parser = Inverse3Parser()
        parser.expect = frozenset({STATE, HEARTBEAT})
        states = [v for k, v in parser.feed(rng.integers(0, 256, 40, dtype=np.uint8).tobytes() + frame)
                  if k == "state"]
        assert len(states) == 1
        np.testing.assert_allclose(np.r_[states[0][0], states[0][1]], truth, atol=1e-7)


def test_device_cut_force_reports_the_rising_edge_of_the_watchdog_bit_once():
    from devices.framing import STATUS_CLAMPED, STATUS_FORCE_ON, STATUS_WATCHDOG, device_cut_force
    assert device_cut_force(STATUS_WATCHDOG, 0)
    assert device_cut_force(STATUS_WATCHDOG | STATUS_CLAMPED, STATUS_FORCE_ON)
    assert not device_cut_force(STATUS_WATCHDOG, STATUS_WATCHDOG)      # still set: reported already
    assert not device_cut_force(STATUS_FORCE_ON | STATUS_CLAMPED, 0)
    assert not device_cut_force(0, STATUS_WATCHDOG)                    # cleared by the next command
