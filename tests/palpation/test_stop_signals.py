"""SIGTERM / SIGHUP end a session as Ctrl-C does -- force zeroed, device closed, trace saved -- with exit 128 + N."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from palpation.stop_signals import SessionSignal, exit_status, signal_number, signals_end_session

REPO_ROOT = Path(__file__).resolve().parents[2]
needs_default_sigterm = pytest.mark.skipif(signal.getsignal(signal.SIGTERM) != signal.SIG_DFL,
                                           reason="the test runner handles SIGTERM itself")


def test_exit_status_is_128_plus_the_signal():
    assert exit_status(KeyboardInterrupt()) == 130
    assert exit_status(SessionSignal(signal.SIGTERM)) == 143
    assert exit_status(SessionSignal(signal.SIGHUP)) == 129
    assert isinstance(SessionSignal(signal.SIGTERM), KeyboardInterrupt)  # every Ctrl-C path handles it
    assert str(SessionSignal(signal.SIGTERM)) == "SIGTERM"
    assert signal_number("SIGTERM") == 15 and signal_number("SIGINT") == 2
    assert signal_number("stroke finished") is None and signal_number("SIG_DFL") is None
    assert signal_number("SIGNOTHING") is None


@needs_default_sigterm
def test_sigterm_raises_once_then_lets_the_shutdown_finish_and_the_default_comes_back():
    finished = []
    with pytest.raises(SessionSignal) as err:
        with signals_end_session():
            try:
                os.kill(os.getpid(), signal.SIGTERM)  # the handler runs before the next line
                pytest.fail("SIGTERM did not raise")
            finally:
                os.kill(os.getpid(), signal.SIGTERM)  # a second one while shutting down: ignored
                finished.append("zeroed")
    assert err.value.signum == signal.SIGTERM and finished == ["zeroed"]
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


@needs_default_sigterm
@pytest.mark.parametrize("first,second", [(signal.SIGTERM, signal.SIGINT), (signal.SIGINT, signal.SIGTERM)])
def test_a_ctrl_c_and_a_sigterm_one_after_the_other_raise_once(first, second):
    """Mixed signals during the shutdown: the second is ignored, whichever came first."""
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finished = []
    with pytest.raises(KeyboardInterrupt) as err:
        with signals_end_session():
            try:
                os.kill(os.getpid(), first)
                pytest.fail(f"{first.name} did not raise")
            finally:
                os.kill(os.getpid(), second)  # during the zeroing: must not raise again
                finished.append("zeroed")
    assert finished == ["zeroed"]
    assert exit_status(err.value) == 128 + int(first)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_an_ignored_signal_stays_ignored():
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        with signals_end_session():
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)


# A real SIGTERM delivered to `palpate --sim` in the middle of its loop (at tick 1200, in contact), in a fresh interpreter;
# every force written to the simulated stylus is recorded and the last two printed.
_SIGTERM_MID_LOOP = """
import json, os, signal, sys
import numpy as np
from devices import sim
from palpation import servo
from palpation.cli import main
real_step, real_write, real_zero = servo.ServoLoop.step, sim.SimulatedStylus.write_force, sim.SimulatedStylus.zero
calls, written = [0], []
def step(self, *a):
    calls[0] += 1
    if calls[0] == 1200:
        os.kill(os.getpid(), signal.SIGTERM)
    return real_step(self, *a)
servo.ServoLoop.step = step
sim.SimulatedStylus.write_force = lambda self, f: (written.append(np.abs(f).max()), real_write(self, f))
sim.SimulatedStylus.zero = lambda self: (written.append(0.0), real_zero(self))
status = main(sys.argv[1:])
print(json.dumps({"forces": [float(f) for f in written[-3:]], "ticks": calls[0]}))
sys.exit(status)
"""


def test_sigterm_mid_loop_zeroes_the_stylus_saves_the_trace_and_exits_143(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", _SIGTERM_MID_LOOP, "--sim", "--lines", "2", "--out", str(out),
                           "--no-plot"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 143, proc.stderr  # before: -15, killed with nothing saved and no zero
    assert "palpate: terminated by SIGTERM" in proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["forces"][-2] > 0.3 and report["forces"][-1] == 0.0  # in contact, then zeroed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["stop_signal"] == "SIGTERM"
    from palpation.trace import load_trace

    assert 1190 <= len(load_trace(out / "trace.npz")) <= 1200
