"""palpation.bench_sim measures the loop, a step, the null tick and the whole command, and reports them."""

from __future__ import annotations

import json


def test_sim_bench_runs_and_reports(tmp_path):
    from palpation.bench_sim import main

    report = tmp_path / "sim.md"
    assert main(["--lines", "1", "--repeat", "1", "--report", str(report)]) == 0
    result = json.loads(report.with_suffix(".json").read_text())
    loop, command = result["loop"], result["whole_command"]
    assert loop["ticks"] > 1000 and loop["simulated_s"] == command["simulated_s"]
    assert loop["null_tick_us"] > 0 and loop["step_median_us"] > 0 and command["x_realtime"] > 0
    assert "null tick" in report.read_text() and result["command"].startswith("python -m palpation.bench_sim")
    assert "Issue 15's targets" in report.read_text()


def test_sim_targets_say_met_not_met_or_loaded():
    """Wall-clock targets missed on a loaded machine are undecided, not failed; the step's is decided."""
    from palpation.bench_sim import targets

    def result(loop_x, step_us, load):
        return {"load_average_start": [load, 0.0, 0.0],
                "loop": {"loop_x_realtime": loop_x, "step_median_us": step_us},
                "whole_command": {"command": "python -m palpation --sim", "x_realtime": 12.0}}

    assert [row[2] for row in targets(result(55.0, 17.0, 0.2))] == [True, True, True]
    assert [row[2] for row in targets(result(40.0, 21.0, 0.2))] == [True, False, False]
    assert [row[2] for row in targets(result(40.0, 21.0, 4.0))] == [True, None, False]
