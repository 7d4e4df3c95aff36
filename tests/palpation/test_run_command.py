"""``palpate --sim``: outputs, options, errors."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from depth.estimation.heightfield import Heightfield, load_heightfield, save_heightfield
from depth.synthetic.skin_model import generate_skin
from palpation.cli import main
from palpation.samples import sample_heightfield_path
from palpation.trace import COLUMNS, load_trace

REQUIRED = ["t_s", "device_x_m", "device_y_m", "device_z_m", "proxy_x_m", "proxy_y_m", "proxy_z_m",
            "force_x_n", "force_y_n", "force_z_n", "contact", "lateness_s"]


@pytest.fixture(scope="module")
def small_hf(tmp_path_factory):
    path = tmp_path_factory.mktemp("hf") / "skin.npz"
    save_heightfield(Heightfield(generate_skin((96, 96), 40e-6, seed=9).height_m, (40e-6, 40e-6)), path)
    return path


def test_palpate_sim_with_no_other_argument_writes_everything(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["--sim", "--duration-s", "3", "--no-plot"]) == 0  # bundled heightfield, raster
    out = tmp_path / "palpation-out"
    assert {p.name for p in out.iterdir()} == {"trace.npz", "trace.csv", "summary.json"}
    printed = capsys.readouterr().out
    assert "ticks" in printed and "texture fidelity" in printed and "palpation-out" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == 3000 and summary["fault"] == "" and summary["starts_and_ends_out_of_contact"]
    assert summary["contact_work_j"] < 0 and 0.5 < summary["mean_contact_force_n"] < 1.5
    # The default is the skin-like tissue: pressed at 1 N its furrows flatten, so the texture
    # is reported but faint; tests/palpation/test_tissue.py checks it under --tissue rigid.
    assert summary["texture_fidelity"] is not None
    # safety events (time, kind, force before and after) in the summary and the trace's metadata
    assert [e["kind"] for e in summary["safety_events"]] == ["engaged"] and summary["deadline_trips"] == 0
    assert set(summary["safety_events"][0]) == {"t_s", "kind", "detail", "force_before_n", "force_after_n"}
    from palpation.trace import load_trace

    assert load_trace(out / "trace.npz").metadata["safety_events"] == summary["safety_events"]


def test_trace_csv_has_the_exact_columns(small_hf, tmp_path):
    assert main(["--sim", "--heightfield", str(small_hf), "--stroke", "line", "--out", str(tmp_path), "--no-plot"]) == 0
    with open(tmp_path / "trace.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header == list(COLUMNS)
    for name in REQUIRED:
        assert header.count(name) == 1
    contact = {row[header.index("contact")] for row in rows[1:]}
    assert contact == {"0", "1"}
    trace = load_trace(tmp_path / "trace.npz")
    assert len(trace) == len(rows) - 1
    assert np.allclose(trace["force_z_n"], [float(r[header.index("force_z_n")]) for r in rows[1:]])
    # heightfield frame: the stroke stays over the patch (0 .. 3.8 mm)
    assert 0 < trace["device_x_m"].min() and trace["device_x_m"].max() < 95 * 40e-6


def test_plot_and_options(small_hf, tmp_path, capsys):
    args = ["--sim", "--heightfield", str(small_hf), "--stroke", "press", "--force-n", "2", "--duration-s", "2.2",
            "--stiffness-n-per-mm", "1.2", "--friction", "0.5", "--seed", "3", "--out", str(tmp_path)]
    assert main(args) == 0
    assert (tmp_path / "force_trace.png").stat().st_size > 20_000
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ticks"] == 2200 and summary["max_force_n"] == pytest.approx(2.0, rel=0.05)
    trace = load_trace(tmp_path / "trace.npz")
    assert trace.metadata["render_params"]["stiffness_n_per_m"] == 1200.0
    assert trace.metadata["render_params"]["mu_kinetic"] == pytest.approx(0.35)


def test_device_uri_and_realtime(small_hf, tmp_path):
    args = ["--device", "sim:press?hold_s=0.1", "--heightfield", str(small_hf), "--realtime", "--out", str(tmp_path),
            "--no-plot"]
    assert main(args) == 0
    trace = load_trace(tmp_path / "trace.npz")
    assert trace.metadata["realtime"] and trace["lateness_s"].max() > 0.0


@pytest.mark.parametrize("args, message", [
    (["--stiffness-n-per-mm", "5"], "exceeds the Simulated stylus's maximum"),
    (["--speed-mm-s", "-1"], "--speed-mm-s must be positive"),
    (["--friction", "0.2,0.4"], "kinetic 0.4 must not exceed static 0.2"),
    (["--duration-s", "1"], "duration must exceed"),
    (["--heightfield", "/nonexistent.npz"], "no such heightfield file"),
    (["--device", "warp:9"], "unknown device scheme"),
    (["--scale", "100"], "larger than the Simulated stylus workspace"),
])
def test_bad_input_is_one_line_error(args, message, tmp_path, capsys):
    assert main(["--sim", *args, "--out", str(tmp_path)] if "--device" not in args else [*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("palpate: error: ") and message in err and "Traceback" not in err


def test_bundled_sample_is_a_valid_heightfield_of_the_right_size_class(tmp_path):
    hf = load_heightfield(sample_heightfield_path())
    assert 10e-3 <= max(hf.extent_m) <= 20e-3 and min(hf.shape) >= 128
    assert sample_heightfield_path().stat().st_size < 1_000_000


@pytest.mark.parametrize("signal_name,status,said", [("SIGINT", 130, "palpate: interrupted"),
                                                     ("SIGTERM", 143, "palpate: terminated by SIGTERM")])
def test_ctrl_c_or_sigterm_saves_the_trace_so_far_and_leaves_zero_force(small_hf, tmp_path, monkeypatch, capsys,
                                                                        signal_name, status, said):
    import signal

    from palpation import servo
    from palpation.stop_signals import SessionSignal

    real_step = servo.ServoLoop.step
    calls = {"n": 0}

    def step(self, *args):
        calls["n"] += 1
        if calls["n"] == 1200:  # what Ctrl-C, or palpation.stop_signals' SIGTERM handler, raises mid-tick
            raise KeyboardInterrupt if signal_name == "SIGINT" else SessionSignal(signal.SIGTERM)
        return real_step(self, *args)

    monkeypatch.setattr(servo.ServoLoop, "step", step)
    written = []
    from devices import sim

    real_write = sim.SimulatedStylus.write_force
    real_zero = sim.SimulatedStylus.zero
    monkeypatch.setattr(sim.SimulatedStylus, "write_force", lambda self, f: (written.append(np.array(f)), real_write(self, f)))
    monkeypatch.setattr(sim.SimulatedStylus, "zero", lambda self: (written.append(np.zeros(3)), real_zero(self)))
    real_close = sim.SimulatedStylus.close
    closed = []
    monkeypatch.setattr(sim.SimulatedStylus, "close", lambda self: (closed.append(len(written)), real_close(self)))
    assert main(["--sim", "--heightfield", str(small_hf), "--out", str(tmp_path), "--no-plot"]) == status
    assert said in capsys.readouterr().err
    assert len(load_trace(tmp_path / "trace.npz")) == 1199
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["stop_signal"] == signal_name
    assert np.abs(written[-2]).max() > 0.3 and np.all(written[-1] == 0.0)  # in contact, then zeroed
    assert closed and closed[0] == len(written)  # the device closed after the zero, with nothing written since


def test_bench_command_runs(tmp_path, capsys):
    assert main(["bench-servo", "--realtime-s", "0.2", "--compute-s", "2", "--out", str(tmp_path),
                 "--report", str(tmp_path / "servo.md")]) == 0
    result = json.loads((tmp_path / "bench-servo.json").read_text())
    assert result["compute"]["servo_step_us"]["median"] > 0
    assert {"empty_pacing_loop", "servo_loop"} <= set(result["realtime"])
    assert "ServoLoop.step" in capsys.readouterr().out
    report = (tmp_path / "servo.md").read_text()
    assert report.startswith("# Servo loop") and "`palpate bench-servo --realtime-s 0.2 --compute-s 2`" in report
    assert "| ServoLoop.step (null device) |" in report and "| servo loop |" in report
    beside = json.loads((tmp_path / "servo.json").read_text())
    assert beside["compute"]["ticks"] == result["compute"]["ticks"] and "load_average" in beside["machine"]


def test_a_real_device_is_opened_only_after_the_surface_is_prepared(monkeypatch, tmp_path):
    """Preparing the surface can take minutes; a device opened before it would sit unserviced (its
    firmware keep-alive trips) and a Ctrl-C or a refused setting there must not involve it."""
    import devices.registry
    import palpation.surface

    opened = []
    monkeypatch.setattr(devices.registry, "open_device", lambda uri: opened.append(uri))

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(palpation.surface, "touchable_heights", interrupted)
    assert main(["--device", "serial:/dev/ttyHAPTIC-none", "--no-plot", "--out", str(tmp_path / "o")]) == 130
    assert opened == []
    assert main(["--device", "serial:/dev/ttyHAPTIC-none", "--denoise", "none", "--pilot", "learned", "--no-plot",
                 "--out", str(tmp_path / "o")]) == 2  # a pilot the denoiser would ignore: refused, no device
    assert opened == []


def test_press_grid_prepares_the_surface_once(monkeypatch, tmp_path):
    import palpation.scene
    import palpation.surface

    calls = []
    real = palpation.surface.touchable_heights

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(palpation.surface, "touchable_heights", counting)
    monkeypatch.setattr(palpation.scene, "touchable_heights", counting)
    assert main(["--sim", "--stroke", "press-grid", "--grid", "2", "--no-plot", "--out", str(tmp_path / "g")]) == 0
    assert len(calls) == 1
