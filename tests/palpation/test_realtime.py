"""The servo loop in its own process: shared state, parameters, and a zero force on every way out."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from depth.estimation.heightfield import Heightfield
from depth.synthetic.skin_model import generate_skin
from palpation.realtime import ServoProcess, ServoStartError, lateness_summary
from palpation.shared_state import LIVE_STATE, STATUS_FAULTED, STATUS_STOPPED, SeqlockRecord
from tests.palpation.realtime_probe import PROBE, seqlock_writer, orphan_servo

FACTORY = "tests.palpation.realtime_probe:open_probe"


@pytest.fixture(scope="module")
def hf() -> Heightfield:
    skin = generate_skin((48, 48), 60e-6, seed=1)
    return Heightfield(skin.height_m, skin.spacing_m)


@pytest.fixture
def probe():
    with SeqlockRecord(PROBE) as rec:
        yield rec


def _servo(hf, probe, mode="ok", tick=0, **options) -> ServoProcess:
    return ServoProcess(hf, f"probe:{probe.name}:{mode}:{tick}", device_factory=FACTORY, **options)


def _wait(predicate, timeout_s=5.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_seqlock_reader_never_sees_a_torn_record():
    rec = SeqlockRecord(LIVE_STATE)
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    try:
        writer = ctx.Process(target=seqlock_writer, args=(rec.name, stop, 10.0))
        writer.start()
        assert _wait(lambda: rec.sequence > 0, 10.0)
        seen = set()
        t_end = time.monotonic() + 3.0
        while writer.is_alive() and len(seen) < 300 and time.monotonic() < t_end:
            flat = rec.read_flat(timeout_s=1.0)
            assert np.all(flat == flat[0]), "torn read: fields from different writes"
            seen.add(flat[0])
        stop.set()
        writer.join(5)
        assert len(seen) >= 10  # the reader really raced the writer
    finally:
        rec.close()
        rec.unlink()


def test_seqlock_record_fields_round_trip_and_bad_name():
    with SeqlockRecord(LIVE_STATE) as rec:
        rec.write({"device_m": [1.0, 2.0, 3.0], "contact": 1.0})
        other = SeqlockRecord(LIVE_STATE, name=rec.name)
        got = other.read()
        assert np.array_equal(got["device_m"], [1.0, 2.0, 3.0]) and got["contact"] == 1.0 and got["tick"] == 0.0
        assert rec.sequence == 2
        other.close()
    with pytest.raises(ValueError, match="no shared memory block"):  # freed on leaving the block
        SeqlockRecord(LIVE_STATE, name=rec.name)
    with pytest.raises(ValueError, match="no shared memory block"):
        SeqlockRecord(LIVE_STATE, name="palpate-no-such-block")


def test_live_state_runs_at_1khz_and_stop_zeroes_force(hf, probe):
    servo = _servo(hf, probe, keep_lateness_ticks=5000).start()
    try:
        # Pressing into the skin: once the safety envelope has ramped in, the force is up.
        assert _wait(lambda: probe.read()["nonzero_writes"] > 50)
        state = servo.read_state()
        assert state["contact"] == 1.0 and state["force_n"][2] > 0
        assert state["device_m"][2] < state["proxy_m"][2]  # device below the proxy on the skin
        t0, k0 = time.perf_counter(), servo.read_state()["tick"]
        time.sleep(0.5)
        rate = (servo.read_state()["tick"] - k0) / (time.perf_counter() - t0)
        assert 500 < rate < 1100  # about 1 kHz; stalls on a loaded machine lose ticks, never add any
    finally:
        result = servo.stop()
    assert result.fault is None and result.stop_reason == "stop requested"
    assert np.array_equal(probe.read()["force_n"], np.zeros(3))
    assert probe.read()["closed"] == 1.0
    assert servo.read_state is not None and result.ticks > 500
    summary = lateness_summary(result.lateness_s)
    assert summary["ticks"] == result.ticks and 0 <= summary["on_time_fraction"] <= 1


def test_parameters_apply_between_ticks_and_are_echoed(hf, probe):
    with _servo(hf, probe) as servo:
        servo.set_parameter("stiffness_n_per_m", 400.0)
        servo.set_parameter("friction", 0.4)
        assert _wait(lambda: servo.read_state()["stiffness_n_per_m"] == 400.0)
        assert servo.read_state()["friction"] == pytest.approx(0.4)
        servo.set_parameter("stiffness_n_per_m", 1e9)  # clamped to the device's maximum
        assert _wait(lambda: servo.read_state()["stiffness_n_per_m"] == 2000.0)
        servo.set_parameter("height_gain", 2.0)
        assert _wait(lambda: servo.read_state()["height_gain"] == 2.0)
        with pytest.raises(ValueError, match="unknown servo parameter"):
            servo.set_parameter("gravity", 1.0)
        with pytest.raises(ValueError, match="finite number"):
            servo.set_parameter("friction", float("nan"))
        assert servo.is_alive()


@pytest.mark.parametrize("mode,kind", [("device_error", "device error"), ("loop_fault", "loop fault")])
def test_fault_in_the_loop_zeroes_force_and_reports(hf, probe, mode, kind):
    servo = _servo(hf, probe, mode=mode, tick=1500).start()
    assert _wait(lambda: not servo.is_alive(), 10.0)
    result = servo.stop()
    assert result.fault.startswith(kind)
    assert probe.read()["nonzero_writes"] > 0  # it was pushing before the fault
    assert np.array_equal(probe.read()["force_n"], np.zeros(3))
    assert probe.read()["closed"] == 1.0


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_in_the_servo_process_zeroes_force_and_closes_the_device(hf, probe, signum):
    servo = _servo(hf, probe).start()
    assert _wait(lambda: probe.read()["nonzero_writes"] > 10)
    os.kill(servo.pid, signum)
    assert _wait(lambda: not servo.is_alive())
    result = servo.stop()
    assert result.fault is None and result.stop_reason == signal.Signals(signum).name
    assert result.stop_signal == signum and result.interrupted == (signum == signal.SIGINT)
    assert np.array_equal(probe.read()["force_n"], np.zeros(3))
    assert probe.read()["closed"] == 1.0


def test_the_surface_is_prepared_before_the_start_limit_counts(hf, probe, monkeypatch):
    """A preparation that takes far longer than the start limit (1000 s on a moved clock) must not
    make the start fail: the limit counts only the servo process's own start."""
    import palpation.live_loop
    import palpation.realtime
    from palpation.surface import SurfaceParams, touchable_heights

    offset = [0.0]
    real_now, real_prepare = palpation.realtime._now, palpation.live_loop.prepare_touchable
    calls = []

    def slow_prepare(heightfield, progress=None):
        calls.append(heightfield.z.shape)
        offset[0] += 1000.0  # a 1000 s preparation, without waiting for it
        return real_prepare(heightfield, progress)

    monkeypatch.setattr(palpation.realtime, "_now", lambda: real_now() + offset[0])
    monkeypatch.setattr(palpation.live_loop, "prepare_touchable", slow_prepare)
    std = np.full(hf.z.shape, 4e-6, np.float32)
    std[:, :24] = 0.0  # the left half says it is clean
    uncertain = Heightfield(hf.z, hf.spacing_m, z_std_m=std)
    servo = _servo(uncertain, probe)
    try:
        servo.start(timeout_s=palpation.realtime.START_TIMEOUT_S)
        assert calls == [hf.z.shape]  # in this process, once: the servo process took the prepared surface
        prepared = palpation.realtime.SharedArray.attach(*servo.spec.touchable)
        # the live session's surface is driven by the map's z_std_m (the servo process used to drop it)
        expected = touchable_heights(hf.z, hf.spacing_m, SurfaceParams(), std)
        assert np.array_equal(prepared.array, expected)
        assert not np.array_equal(expected, touchable_heights(hf.z, hf.spacing_m, SurfaceParams()))
        prepared.close()
    finally:
        result = servo.stop()
    assert result.fault is None and result.ticks > 0


def test_a_start_past_the_limit_is_one_clear_error_naming_the_map(hf, probe, monkeypatch):
    import palpation.realtime

    monkeypatch.setattr(palpation.realtime, "START_TIMEOUT_S", 1e-3)  # shrunk: no servo process starts in 1 ms
    servo = _servo(hf, probe)
    with pytest.raises(ServoStartError) as err:
        servo.start()
    message = str(err.value)
    assert "\n" not in message and "within 0.001 s" in message and "heightfield 48x48 cells" in message
    assert "prepared before, in" in message
    assert servo.result is not None and not servo._process.is_alive()  # stopped, shared memory freed
    assert probe.read()["writes"] == 0 or np.array_equal(probe.read()["force_n"], np.zeros(3))


def test_ctrl_c_while_preparing_stops_before_any_process_starts(hf, probe, monkeypatch):
    import palpation.live_loop

    def interrupted(heightfield, progress=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(palpation.live_loop, "prepare_touchable", interrupted)
    servo = _servo(hf, probe)
    with pytest.raises(KeyboardInterrupt):
        servo.start()
    assert servo.pid is None
    result = servo.stop()
    assert result.fault is None and result.stop_reason == "not started"
    assert probe.read()["open"] == 0.0


def test_a_failing_surface_preparation_frees_the_shared_memory(hf, probe, monkeypatch):
    """Bad pilot weights or a bad map while preparing: the error propagates, no process ran, and the
    heightfield's and the live state's shared memory is gone (the viewer does not call stop then)."""
    from multiprocessing import shared_memory

    import palpation.live_loop

    def broken(heightfield, progress=None):
        raise ValueError("pilot weights file is not a pilot network")

    monkeypatch.setattr(palpation.live_loop, "prepare_touchable", broken)
    servo = _servo(hf, probe)
    names = [servo._hf.name, servo._live.name]
    with pytest.raises(ValueError, match="pilot weights"):
        servo.start()
    assert servo.pid is None and servo.result is not None and servo.result.stop_reason == "not started"
    for name in names:
        with pytest.raises(FileNotFoundError):
            shared_memory.SharedMemory(name=name)
    assert probe.read()["open"] == 0.0


def test_dead_parent_stops_the_loop_with_zero_force(hf, probe):
    parent = mp.get_context("spawn").Process(target=orphan_servo, args=(probe.name, hf.z, hf.spacing_m))
    parent.start()
    parent.join(20)
    assert parent.exitcode == 0
    assert _wait(lambda: probe.read()["closed"] == 1.0, 5.0)
    assert np.array_equal(probe.read()["force_n"], np.zeros(3))


def test_device_that_cannot_open_is_a_clear_error(hf):
    with pytest.raises(ServoStartError, match="servo loop did not start: device error: DeviceDisconnected"):
        ServoProcess(hf, "probe:palpate-no-such-block:ok:0", device_factory=FACTORY).start()


def test_status_is_stopped_after_stop(hf, probe):
    servo = _servo(hf, probe).start()
    live = SeqlockRecord(LIVE_STATE, name=servo.spec.live_name)
    servo._stop.set()
    assert _wait(lambda: live.read()["status"] == STATUS_STOPPED)
    assert np.array_equal(live.read()["force_n"], np.zeros(3))
    live.close()
    servo.stop()
    assert STATUS_FAULTED != STATUS_STOPPED


class _PressingHand:
    """Mechanism of an emulated DIY device: descends from 0.3 mm above the skin's top (the
    workspace centre) to 0.5 mm below it at 1 mm/s, and stays (the envelope engages, then presses)."""

    def __init__(self, info):
        self.centre = np.asarray(info.workspace_centre_m, dtype=float)
        self.t0 = time.monotonic()
        self.k = 0

    def read(self):
        from devices.base import DeviceState

        self.k += 1
        z = max(0.3e-3 - 1e-3 * (time.monotonic() - self.t0), -0.5e-3)
        return DeviceState(self.k * 1e-3, self.centre + np.array([0.0, 0.0, z]), np.zeros(3))

    def write_force(self, force_n):
        pass


def test_sigkill_of_the_servo_process_parent_reopens_the_port_and_zeroes(hf, tmp_path):
    """No finally runs after a SIGKILL: the parent reopens the (emulated DIY) port and commands zero.
    The emulator's keep-alive is 60 s here, so the zero can only come from the parent."""
    from devices.base import DeviceInfo, load_profile
    from devices.emulators.diy import diy_emulator

    info = DeviceInfo(**{**load_profile("sim").__dict__, "name": "DIY emulator"})
    emu = diy_emulator(mechanism=_PressingHand(info), info=info, keepalive_ms=60000, link_path=tmp_path / "tty")
    with emu:
        servo = ServoProcess(hf, f"serial:{emu.port}?protocol=diy&timeout_ms=500")
        servo.start()
        try:
            assert _wait(lambda: np.linalg.norm(emu.applied_force) > 0.05, 10.0), "force never came on"
            os.kill(servo.pid, signal.SIGKILL)
            assert _wait(lambda: not servo._process.is_alive(), 5.0)
            assert np.linalg.norm(emu.applied_force) > 0.05      # the killed loop left its force on
            state = servo.read_state()                            # what the viewer does every frame
            assert np.all(emu.applied_force == 0.0)
            assert state["status"] == STATUS_FAULTED
            assert "reopened" in servo.crash_note and "commanded zero" in servo.crash_note
        finally:
            result = servo.stop()
    assert "exit code -9" in result.fault
