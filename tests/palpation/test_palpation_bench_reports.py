"""The benchmarks write their Markdown report (provenance header, tables) and its JSON beside it."""

import json

import pytest


def _check(md_path, title, command):
    text = md_path.read_text()
    assert text.startswith(f"# {title}") and f"`{command}" in text and "load average" in text
    data = json.loads(md_path.with_suffix(".json").read_text())
    assert data["command"].startswith(command) and "cpus" in data["machine"]
    return text, data


@pytest.mark.slow
def test_bench_realtime_writes_its_report(tmp_path):
    from palpation.bench_realtime import main
    from palpation.viewer import ViewerUnavailable

    report = tmp_path / "rt.md"
    try:
        assert main(["--seconds", "1", "--size", "160x120", "--no-yield", "--report", str(report)]) == 0
    except ViewerUnavailable as exc:
        pytest.skip(f"no offscreen OpenGL here: {exc}")
    text, data = _check(report, "Servo loop punctuality", "python -m palpation.bench_realtime --seconds 1")
    assert "| alone |" in text and "| with viewer |" in text
    assert data["phases"]["with_viewer"]["frames"] > 0 and data["viewer_yields_cpu"] is False


def test_bench_devices_writes_its_report(tmp_path, capsys):
    from palpation.cli import main

    report = tmp_path / "dev.md"
    assert main(["bench-devices", "--exchanges", "30", "--protocols", "hid", "--report", str(report)]) == 0
    text, data = _check(report, "Device protocols", "palpate bench-devices --exchanges 30 --protocols hid")
    assert "| hid |" in text and data["results"][0]["exchanges"] == 30 and data["results"][0]["rate_hz"] > 0


def test_bench_devices_refuses_an_unknown_protocol(capsys):
    from palpation.cli import main

    assert main(["bench-devices", "--protocols", "usb"]) == 2
    assert "--protocols: unknown protocol(s) usb" in capsys.readouterr().err


def test_bench_surface_writes_its_report(tmp_path, capsys):
    from palpation.bench_surface import main

    report = tmp_path / "surface.md"
    assert main(["--sizes", "40", "--report", str(report)]) == 0
    text, data = _check(report, "Surface preparation before a live session's first tick",
                        "python -m palpation.bench_surface --sizes 40")
    rows = data["rows"]
    assert [(r["cells"], r["z_std_m"]) for r in rows] == [(40, False), (40, True)]
    assert all(r["prepare_s"] > 0 and r["steps_done"] == r["progress_steps"] > 0 for r in rows)
    assert rows[0]["servo_start_s"] > 0 and rows[1]["servo_start_s"] is None
    assert "| 40x40 |" in text and report.with_suffix(".png").is_file()
