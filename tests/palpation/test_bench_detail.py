"""palpation.bench_detail: each configuration of a light field runs once, and the report is written."""

import json

from palpation import bench_detail


def test_each_configuration_runs_once_and_the_report_has_every_row(tmp_path, monkeypatch):
    calls = []
    bands = [{"correlation": 0.5, "gain": 0.5}] * 5
    scores = {"bands": bands, "wrinkle_depth_4px": 0.5, "mse_x100": 0.01}

    def fake_agreement(lightfield, spacing_m, overrides=None, stages=True):
        calls.append((tuple(sorted((overrides or {}).items())), stages))
        return {"c_mu": scores, "final": scores} if stages else {"final": scores}

    monkeypatch.setattr(bench_detail, "stage_agreement", fake_agreement)
    monkeypatch.setattr(bench_detail, "_lightfield", lambda cfg, work: object())
    report = tmp_path / "detail.md"
    assert bench_detail.main(["--seeds", "2018", "--report", str(report)]) == 0
    cases = 2  # the realistic parallax and the parallax as filed
    distinct = {tuple(sorted(o.items())) for o in [*bench_detail.REFINEMENTS.values(), *bench_detail.ABLATIONS.values()]}
    assert len(calls) == cases * len(distinct)  # the ablation's default and C_μ-alone rows reuse the stage runs
    data = json.loads(report.with_suffix(".json").read_text())
    assert len(data["cases"]) == cases * (len(bench_detail.REFINEMENTS) + len(bench_detail.ABLATIONS))
