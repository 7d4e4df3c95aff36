"""Every fault of issue 6, injected through the emulators, on all three drivers.

The promise each test checks: a clear DeviceError (or a counted, recovered frame), never a
crash, and never a force left standing on the device.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from devices.base import DeviceDisconnected, DeviceError, DeviceTimeout, ProtocolError
from devices.guard import EncoderGlitch

PUSH = np.array([0.0, 0.0, 1.0])


def _exchanges(dev, n: int, force=PUSH) -> None:
    for _ in range(n):
        dev.read()
        dev.write_force(force)


def test_exchange_applies_the_commanded_force_and_close_zeroes_it(rig):
    dev = rig.make()
    with dev:
        assert np.all(rig.emu.applied_force == 0)
        _exchanges(dev, 5)
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)
        state = dev.read()
        assert state.position_m.shape == (3,) and np.all(np.isfinite(state.position_m))
    assert np.all(rig.emu.applied_force == 0)
    assert not dev.is_open


def test_force_above_the_device_limit_is_clamped(rig):
    with rig.make() as dev:
        dev.read()
        dev.write_force([0.0, 0.0, 100.0])
        dev.read()
        assert np.linalg.norm(rig.emu.applied_force) <= dev.info.max_force_n + 1e-5


def test_bad_force_is_refused_with_value_error(rig):
    with rig.make() as dev:
        with pytest.raises(ValueError, match="force"):
            dev.write_force([0.0, float("nan"), 0.0])
        with pytest.raises(ValueError, match="force"):
            dev.write_force([1.0, 2.0])


def test_bad_force_after_a_good_one_leaves_zero_force_applied(rig):
    with rig.make() as dev:
        _exchanges(dev, 3)
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)
        with pytest.raises(ValueError, match="force"):
            dev.write_force([0.0, float("nan"), 0.0])
        np.testing.assert_array_equal(dev.force_n, np.zeros(3))
        dev.read()  # one more exchange: the device has applied what the host sent
        np.testing.assert_array_equal(rig.emu.applied_force, np.zeros(3))


def test_firmware_keepalive_drops_force_when_host_goes_silent(make_rig, rig):
    if rig.kind == "inverse3":
        pytest.skip("not applicable: nothing public says an Inverse3 drops its force on a keep-alive, "
                    "so its emulator has none (see test_inverse3_emulator_keeps_force_when_host_goes_silent)")
    quick = make_rig(rig.kind, keepalive_ms=150)
    with quick.make() as dev:
        _exchanges(dev, 3)
        np.testing.assert_allclose(quick.emu.applied_force, PUSH, atol=1e-6)
        time.sleep(0.6)
        assert np.all(quick.emu.applied_force == 0)
        dev.read()                       # the link itself is still fine


def test_inverse3_emulator_keeps_force_when_host_goes_silent(make_rig):
    """The risk stated in the docs: an Inverse3 is not assumed to drop a stale force by itself."""
    rig = make_rig("inverse3", keepalive_ms=None)
    with rig.make() as dev:
        _exchanges(dev, 3)
        time.sleep(0.4)
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)


def test_unplug_mid_run_stops_force_reports_and_reconnects(rig):
    dev = rig.make()
    dev.open()
    _exchanges(dev, 5)
    rig.emu.unplug()
    with pytest.raises(DeviceDisconnected):
        _exchanges(dev, 3)
    assert not dev.is_open
    assert np.all(dev.force_n == 0)
    assert np.all(rig.emu.applied_force == 0)
    with pytest.raises(DeviceDisconnected, match="not connected"):
        dev.write_force(PUSH)            # no force goes out through a lost link
    rig.emu.replug()
    dev.reconnect(timeout_s=3.0)
    assert np.all(rig.emu.applied_force == 0)
    _exchanges(dev, 3)
    np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)
    dev.close()
    assert np.all(rig.emu.applied_force == 0)


def test_reconnect_gives_up_with_disconnected_when_device_stays_away(rig):
    dev = rig.make()
    dev.open()
    rig.emu.unplug()
    with pytest.raises(DeviceDisconnected):
        dev.reconnect(timeout_s=0.3, interval_s=0.05)


def test_garbage_before_answers_is_skipped(rig):
    with rig.make() as dev:
        dev.read()
        rig.emu.inject(garbage_replies=5, garbage_bytes=40, seed=3)
        _exchanges(dev, 10)
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)
        assert dev.stats["bad_frames"] + dev.stats["skipped_frames"] > 0 or rig.kind == "inverse3"


def test_one_corrupted_answer_is_retried_and_counted(rig):
    with rig.make() as dev:
        _exchanges(dev, 2)
        rig.emu.inject(corrupt_replies=1)
        _exchanges(dev, 3)
        assert dev.stats["bad_frames"] == 1
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)


def test_persistently_corrupted_answers_raise_protocol_error_with_zero_force(rig):
    with rig.make() as dev:
        _exchanges(dev, 2)
        rig.emu.inject(corrupt_replies=1000)
        with pytest.raises(ProtocolError, match="corrupted|invalid|bad"):
            _exchanges(dev, 3)
        assert np.all(rig.emu.applied_force == 0)
        rig.emu.inject(corrupt_replies=0)
        _exchanges(dev, 2)               # and the link recovers


def test_truncated_answer_is_a_clear_error_or_recovered_never_standing_force(rig):
    with rig.make(timeout_ms=150) as dev:
        _exchanges(dev, 2)
        rig.emu.inject(truncate_replies=1)
        if rig.kind == "hid":            # a short report is dropped; the next one is read
            _exchanges(dev, 2)
            assert dev.stats["bad_frames"] == 1
        else:                            # a frame cut short never completes: the answer is late
            with pytest.raises(DeviceTimeout, match="no (answer|state)"):
                _exchanges(dev, 2)
            assert np.all(rig.emu.applied_force == 0)
        _exchanges(dev, 3)
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)


def test_late_answer_times_out_zeroes_force_and_is_not_taken_for_a_later_one(rig):
    with rig.make(timeout_ms=150) as dev:
        _exchanges(dev, 3)
        rig.emu.inject(delay_s=0.6)
        with pytest.raises(DeviceTimeout):
            _exchanges(dev, 2)
        assert np.all(rig.emu.applied_force == 0)
        rig.emu.inject(delay_s=0.0)
        time.sleep(0.7)                  # the late answers arrive now
        before = rig.emu.core.answers
        state = dev.read()
        dev.write_force(PUSH)
        dev.read()
        assert rig.emu.core.answers > before
        assert np.all(np.isfinite(state.position_m))


def test_device_that_never_answers_the_handshake_gives_a_clear_timeout(rig):
    rig.emu.inject(no_handshake=True)
    dev = rig.make()
    with pytest.raises(DeviceTimeout, match="HELLO|wake-up|DESCRIPTION"):
        dev.open()
    assert not dev.is_open
    assert np.all(rig.emu.applied_force == 0)


def test_encoder_glitch_is_rejected_and_zeroes_the_force(rig):
    with rig.make() as dev:
        _exchanges(dev, 3)
        good = dev.read()
        rig.emu.inject(glitch_samples=1, glitch_offset_m=(0.03, 0.0, 0.0))
        dev.write_force(PUSH)
        with pytest.raises(EncoderGlitch, match="jumped"):
            dev.read()
        assert np.all(rig.emu.applied_force == 0)
        assert dev.stats["glitches"] == 1
        after = dev.read()
        assert np.linalg.norm(after.position_m - good.position_m) < 0.01


def test_heartbeat_frames_between_answers_are_skipped(rig):
    with rig.make() as dev:
        rig.emu.inject(heartbeat_every=1)
        _exchanges(dev, 20)
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)
        if rig.kind == "inverse3":
            assert dev._parser.heartbeats >= 19
        else:
            assert dev.stats["skipped_frames"] >= 19


def test_every_failure_is_a_device_error(rig):
    dev = rig.make()
    with pytest.raises(DeviceError):
        dev.read()                       # not open
    with pytest.raises(DeviceError):
        dev.info if rig.kind != "inverse3" else dev.read()


def test_hid_driver_checks_the_echoed_force_seq(make_rig):
    """A device that stops applying forces (its reports keep echoing an old seq), or echoes a seq
    never sent: ProtocolError, and the fault path zeroes the force."""
    from devices.base import ProtocolError

    rig = make_rig("hid")
    with rig.make(max_stale_echoes=5) as dev:
        _exchanges(dev, 3)
        assert "echo_lag" not in dev.stats                      # in step: every echo is the last seq
        rig.emu.inject(ignore_forces=100)
        with pytest.raises(ProtocolError, match="not applying forces"):
            _exchanges(dev, 10)
        rig.emu.inject(ignore_forces=0)
    rig = make_rig("hid")
    with rig.make() as dev:
        _exchanges(dev, 3)
        rig.emu.inject(echo_seq_offset=100)
        with pytest.raises(ProtocolError, match="not among the last"):
            _exchanges(dev, 2)
        assert np.all(dev.force_n == 0)


def test_diy_requests_are_numbered_1_to_255_so_noise_is_never_a_refusal(make_rig):
    """The firmware answers a frame that failed its CRC with ERROR seq 0: with requests numbered
    1..255 that can never be taken for the refusal of a request (it was fatal for request 0)."""
    from devices.serial.diy import ERROR_CODES, _error_text

    rig = make_rig("diy")
    seqs = []
    with rig.make() as dev:
        for _ in range(600):                                   # more than two wraps
            dev._link.write(b"\x00\x05\x01\x02\x03\x00")       # line noise: a frame with a bad CRC
            dev.read()
            dev.write_force(PUSH)
            seqs.append(dev._request_seq)
        assert 0 not in seqs and min(seqs) == 1 and max(seqs) == 255
        assert dev.stats["skipped_frames"] > 0                 # the ERROR seq 0 answers were skipped
    assert _error_text(bytes([5])).startswith("no HELLO yet") and 5 in ERROR_CODES


def test_a_keepalive_cut_is_latched_until_the_host_commands_zero(make_rig, rig):
    """PROTOCOL.md rule 4: after a cut, a non-zero FORCE is answered but not applied (bit 1 stays
    set) until a FORCE of zero; then forces apply again."""
    if rig.kind == "inverse3":
        pytest.skip("not applicable: the Inverse3 emulator has no keep-alive (see above)")
    from devices.framing import STATUS_WATCHDOG

    with rig.make() as dev:
        _exchanges(dev, 3)
        rig.emu.core.watchdog(float("inf"))            # the firmware's timer fires between packets
        assert np.all(rig.emu.applied_force == 0)
        for _ in range(3):                             # a host that missed the cut keeps pushing
            dev.write_force(PUSH)
            dev.read()
        assert np.all(rig.emu.applied_force == 0) and dev.last_status & STATUS_WATCHDOG
        dev.write_force(np.zeros(3))                   # the host takes the force as off ...
        dev.read()
        dev.write_force(PUSH)                          # ... and only then may push again
        dev.read()
        np.testing.assert_allclose(rig.emu.applied_force, PUSH, atol=1e-6)
        assert not dev.last_status & STATUS_WATCHDOG
