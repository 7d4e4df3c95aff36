"""``palpate view``: screenshot, record, replay, errors; pyglet stays out of the CLI's import."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from depth.estimation.heightfield import Heightfield, save_heightfield
from depth.synthetic.skin_model import generate_skin
from palpation.cli import main
from palpation.viewer import ViewerUnavailable

REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def hf_file(tmp_path_factory):
    skin = generate_skin((96, 96), 60e-6, seed=4)
    path = tmp_path_factory.mktemp("hf") / "skin.npz"
    save_heightfield(Heightfield(skin.height_m, skin.spacing_m, {"source": "test"}), path)
    return path


@pytest.fixture(scope="module", autouse=True)
def needs_gl():
    from palpation.viewer.offscreen import offscreen_window

    try:
        offscreen_window(32, 32).close()
    except ViewerUnavailable as exc:
        pytest.skip(f"no offscreen OpenGL here: {exc}")


@pytest.fixture(autouse=True)
def yields(monkeypatch):
    """Record the viewer's priority drop instead of doing it (it cannot be undone in pytest's process,
    and later servo processes spawned from it would inherit it)."""
    import palpation.realtime

    calls = []
    monkeypatch.setattr(palpation.realtime, "yield_cpu_to_servo", lambda: calls.append(1) or "recorded")
    return calls


def test_yield_cpu_to_servo_raises_the_nice_value():
    code = "import os; from palpation.realtime import yield_cpu_to_servo as y; n = os.nice(0); print(y(), os.nice(0) - n)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO_ROOT)
    assert out.stdout.split()[-1] == "10"


def _png(path):
    import cv2

    img = cv2.imread(str(path))
    assert img is not None, f"{path} is not a PNG"
    return img


def test_cli_import_does_not_load_pyglet():
    code = ("import sys, palpation.cli as c; c.build_parser(['view']); "
            "print(any(m.startswith('pyglet') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO_ROOT)
    assert out.stdout.strip() == "False"


def test_screenshot_with_the_mouse_stylus_shows_skin_and_contact(hf_file, tmp_path, capsys, yields):
    out = tmp_path / "shot.png"
    assert main(["view", "--heightfield", str(hf_file), "--screenshot", str(out), "--size", "320x240",
                 "--screenshot-after-s", "0.8"]) == 0
    img = _png(out)
    assert img.shape == (240, 320, 3)
    assert img[120, 160].tolist() != img[2, 318].tolist()  # skin in the middle, background in the corner
    assert "wrote" in capsys.readouterr().out
    assert yields == [1]  # the viewer gave the CPU to the servo process before rendering


def test_lightfield_centre_view_textures_the_skin(hf_file, tmp_path):
    from depth.lightfield.model import LightField, save_lightfield_npz

    views = np.zeros((3, 3, 96, 96, 3), np.float32)
    views[1, 1, ..., 1] = 0.9  # only the centre view is green
    lf_path = save_lightfield_npz(LightField(views), tmp_path / "lf.npz")
    out = tmp_path / "textured.png"
    assert main(["view", "--heightfield", str(hf_file), "--lightfield", str(lf_path), "--screenshot", str(out),
                 "--size", "160x120", "--screenshot-after-s", "0"]) == 0
    b, g, r = _png(out)[50:70, 70:90].reshape(-1, 3).astype(int).mean(axis=0)  # OpenCV reads BGR
    assert g > r + 40 and g > b + 40


def test_record_a_session_then_replay_it(hf_file, tmp_path):
    rec = tmp_path / "session"
    # No display: the window is an offscreen one; --duration-s closes it like the user would.
    assert main(["view", "--heightfield", str(hf_file), "--record", str(rec), "--duration-s", "1.0",
                 "--size", "200x150", "--stiffness-n-per-mm", "0.5"]) == 0
    from palpation.trace import load_trace

    trace = load_trace(rec / "trace.npz")
    assert len(trace) > 300 and (rec / "trace.csv").is_file()
    assert (rec / "force_trace.png").is_file() and (rec / "summary.json").is_file()  # as palpate --sim
    assert trace.metadata["render_params"]["stiffness_n_per_m"] == 500.0
    assert np.all(np.diff(trace["t_s"]) > 0)
    assert trace.metadata["heightfield"] == str(hf_file)
    import json

    events = trace.metadata["safety_events"]  # every safety event of the live session, time, kind, forces
    assert events and events[0]["kind"] == "engaged" and set(events[0]) >= {"t_s", "force_before_n", "force_after_n"}
    assert json.loads((rec / "summary.json").read_text())["safety_events"] == events
    shot = tmp_path / "replay.png"
    assert main(["view", "--replay", str(rec / "trace.npz"), "--screenshot",
                 str(shot), "--size", "200x150", "--screenshot-after-s", "0.1"]) == 0
    assert _png(shot).shape == (150, 200, 3)
    import argparse

    from palpation.commands.view import _heightfield_path

    assert _heightfield_path(argparse.Namespace(heightfield=None), trace) == hf_file  # replayed on its own skin


def test_screenshot_of_a_simulated_stroke(hf_file, tmp_path):
    out = tmp_path / "sim.png"
    assert main(["view", "--heightfield", str(hf_file), "--device", "sim:press", "--screenshot", str(out),
                 "--size", "200x150", "--screenshot-after-s", "0.5"]) == 0
    assert out.is_file()


@pytest.mark.parametrize("argv,message", [
    (["--size", "big"], "--size must look like"),
    (["--exaggeration", "-1"], "--exaggeration must be positive"),
    (["--replay", "/nonexistent/trace.npz", "--screenshot", "x.png"], "cannot read force trace"),
    (["--replay", "t.npz", "--record", "d"], "cannot be combined"),
    (["--device", "nosuch:thing", "--screenshot", "x.png"], "servo loop did not start: device error"),
    (["--stiffness-n-per-mm", "50", "--screenshot", "x.png"], "invalid setting: stiffness 50000 N/m"),
])
def test_bad_input_is_one_line_error(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["view", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("palpate: error:") and message in err[-1]


@pytest.fixture
def probe_servo(monkeypatch):
    """``palpate view --device probe:...`` opens the test's probe device in the servo process."""
    import functools

    import palpation.realtime
    from palpation.shared_state import SeqlockRecord
    from tests.palpation.realtime_probe import PROBE

    monkeypatch.setattr(palpation.realtime, "ServoProcess",
                        functools.partial(palpation.realtime.ServoProcess,
                                          device_factory="tests.palpation.realtime_probe:open_probe"))
    rec = SeqlockRecord(PROBE)
    yield rec
    rec.close()
    rec.unlink()


def test_closing_the_window_stops_the_loop_with_zero_force(hf_file, probe_servo):
    assert main(["view", "--heightfield", str(hf_file), "--device", f"probe:{probe_servo.name}:ok:0",
                 "--duration-s", "2.0", "--size", "120x90"]) == 0
    probe = probe_servo.read()
    assert probe["nonzero_writes"] > 0 and probe["closed"] == 1.0
    assert np.array_equal(probe["force_n"], np.zeros(3))


def test_device_fault_closes_the_viewer_and_is_reported(hf_file, probe_servo, capsys):
    assert main(["view", "--heightfield", str(hf_file), "--device", f"probe:{probe_servo.name}:device_error:1200",
                 "--duration-s", "20", "--size", "120x90"]) == 1
    assert "stopped on a fault: device error: read failed: DeviceTimeout" in capsys.readouterr().err
    assert np.array_equal(probe_servo.read()["force_n"], np.zeros(3))


@pytest.mark.slow
def test_ctrl_c_stops_viewer_and_servo_loop(hf_file, tmp_path):
    import os
    import signal
    import time

    rec = tmp_path / "interrupted"
    proc = subprocess.Popen([sys.executable, "-m", "palpation", "view", "--heightfield", str(hf_file), "--record",
                             str(rec), "--duration-s", "60", "--size", "100x80"], cwd=REPO_ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        time.sleep(4.0)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole group
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "palpate: interrupted" in err
    assert (rec / "trace.npz").is_file()  # the servo process saved the session on its way out


def _child_pids(pid: int) -> list[int]:
    """Direct children of ``pid`` (Linux /proc)."""
    children = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                children.append(int(entry.name))
    return children


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc to find the servo process")
def test_ctrl_c_that_only_the_servo_process_takes_still_ends_the_command_as_interrupted(hf_file, tmp_path):
    """Ctrl-C goes to the whole process group, and which process handles it first is a race: when the
    servo process stops on it and the viewer closes on the servo's end, the command still exits 130."""
    import os
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "palpation", "view", "--heightfield", str(hf_file),
                             "--duration-s", "60", "--size", "100x80"], cwd=REPO_ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        time.sleep(4.0)
        for child in _child_pids(proc.pid):  # the servo process (a resource tracker, if any, ignores SIGINT)
            os.kill(child, signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "servo loop stopped (SIGINT)" in out
    assert proc.returncode == 130, err
    assert "palpate: interrupted" in err


def _servo_pid(pid: int) -> int | None:
    """The servo process among ``pid``'s children (not multiprocessing's resource tracker)."""
    for child in _child_pids(pid):
        try:
            if b"spawn_main" in Path(f"/proc/{child}/cmdline").read_bytes():
                return child
        except OSError:
            continue
    return None


def _viewer_running(pid: int) -> bool:
    """Whether ``pid``'s main thread has lowered its priority below ours (``yield_cpu_to_servo``): its
    servo process started (its first tick ran) and the viewer is opening its window."""
    import os

    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16]) > os.nice(0)
    except (OSError, IndexError, ValueError):
        return False


def _catches_sigterm(pid: int) -> bool:
    """Whether ``pid`` has a handler for SIGTERM (the SigCgt mask of /proc/PID/status)."""
    import signal

    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc to find the servo process")
@pytest.mark.parametrize("target", ["servo process alone", "whole process group"])
def test_sigterm_ends_the_view_command_with_143_and_the_session_saved(hf_file, tmp_path, target):
    """A supervisor's SIGTERM -- to the servo process alone (the command used to exit 0, as a finished
    session) or to the whole group (the viewer used to die at once: no summary, shared memory leaked) --
    stops the session with zero force and the trace saved, and the command says so with exit 143."""
    import os
    import signal
    import time

    rec = tmp_path / "terminated"
    proc = subprocess.Popen([sys.executable, "-m", "palpation", "view", "--heightfield", str(hf_file), "--record",
                             str(rec), "--duration-s", "60", "--size", "100x80"], cwd=REPO_ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        t_end = time.monotonic() + 30.0
        servo = None
        while time.monotonic() < t_end and not (servo and _catches_sigterm(servo) and _viewer_running(proc.pid)):
            time.sleep(0.05)
            servo = servo or _servo_pid(proc.pid)
        assert servo is not None and proc.poll() is None, "the servo process did not come up"
        time.sleep(0.3)  # the viewer's window
        if target == "servo process alone":
            os.kill(servo, signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, err
    assert "palpate: terminated by SIGTERM" in err and "force zeroed" in out
    assert (rec / "trace.npz").is_file() and (rec / "summary.json").is_file()
    assert "leaked shared_memory" not in err
