"""depth.bench.performance runs end to end on a tiny light field and writes its report."""

from __future__ import annotations

import json


def test_performance_bench_runs_and_reports(tmp_path):
    from depth.bench.performance import main

    report = tmp_path / "perf.md"
    assert main(["--size", "40", "--views", "3", "--compute", "cpu", "--opencv-reference", "--no-fresh",
                 "--report", str(report)]) == 0
    result = json.loads(report.with_suffix(".json").read_text())
    runs = result["runs"]
    assert runs["plain WTA (reference)"]["x_wta"] == 1.0
    batched, previous = runs["paper, batched cost (cpu)"], runs["paper, OpenCV cost (plane by plane)"]
    # the two cost paths are the same method: same accuracy
    assert abs(batched["mse_x100"] - previous["mse_x100"]) <= 1e-3 * previous["mse_x100"]
    assert abs(batched["badpix_007"] - previous["badpix_007"]) <= 0.002
    assert batched["cost_device"] == "cpu" and "×WTA" in report.read_text()
    assert result["machine"]["cpus"] >= 1
    # the runs that show what the defaults changed, and the targets table written from this run
    assert {"paper, 2 expansion cycles (previous default)", "paper, sinc shift (8-tap Lanczos)"} <= set(runs)
    text = report.read_text()
    assert "Issue 15's targets" in text and "≤ 1.5× the plain WTA" in text and "estimated before allocation" in text


def test_depth_targets_decide_on_an_idle_machine_and_wait_on_a_crowded_one():
    from depth.bench.performance import DEFAULT_RUN, PREVIOUS_RUN, targets

    def result(wall, cpu, load):
        run = {"wall_s": wall, "cpu_s": cpu, "x_wta": wall / 6.0, "x_wta_cpu": cpu / 10.0, "mse_x100": 0.007,
               "badpix_007": 0.0, "peak_rss_mib": 900.0, "rss_before_mib": 500.0, "estimated_peak_mib": 475.0}
        wta = {**run, "wall_s": 6.0, "cpu_s": 10.0, "x_wta": 1.0, "x_wta_cpu": 1.0, "mse_x100": 0.66}
        return {"load_average_start": [load, 0, 0], "cpu_count": 2,
                "runs": {"plain WTA (reference)": wta, DEFAULT_RUN: run, PREVIOUS_RUN: dict(run)}}

    verdicts = [row[2] for row in targets(result(4.8, 8.0, 0.1))]
    assert verdicts == [True, True, True, True]
    assert [row[2] for row in targets(result(9.6, 14.0, 0.1))][::2] == [False, False]
    # crowded: the CPU ratio 1.4 leaves the wall ratio undecided; 14 s of CPU on 2 cores cannot be under 5 s
    assert [row[2] for row in targets(result(9.6, 14.0, 8.0))][::2] == [None, False]
    assert [row[2] for row in targets(result(9.6, 8.0, 8.0))][2] is None  # 4 s of CPU per core: undecided


def test_fresh_process_run_gives_the_in_process_bits_and_counts_its_faults():
    import platform
    import sys

    from depth.bench.performance import disparity_digest, fresh_process_run
    from depth.pipeline import DepthConfig, estimate
    from depth.synthetic.lightfield import SynthConfig, synthesize_lightfield

    run = fresh_process_run(40, 3, 5, "1", timeout_s=120)
    lf = synthesize_lightfield(SynthConfig(shape=(40, 40), n_views=3, light="diffuse", seed=5))
    disparity, _, _ = estimate(lf, DepthConfig(compute="cpu"), track_memory=False)
    assert run["digest"] == disparity_digest(disparity)
    assert run["minor_faults"] > 0 and run["wall_s"] > 0 and run["cost_s"] > 0
    assert run["peak_rss_mib"] is None or run["peak_rss_mib"] > 0
    glibc_linux = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"
    assert run["malloc_tuning"] is glibc_linux
