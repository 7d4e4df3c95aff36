"""``palpate --sim --reference-heightfield`` / ``--tip-radius-um``, ``palpate bench-noise``, honest sim devices."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depth.estimation.heightfield import Heightfield, save_heightfield
from depth.synthetic.skin_model import generate_skin
from devices.base import load_profile
from devices.sim import open_sim
from palpation.cli import main
from palpation.noise_bench import add_noise


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("noise")
    clean = Heightfield(generate_skin((64, 64), 80e-6, seed=4).height_m, (80e-6, 80e-6))
    noisy = add_noise(clean, "white", 30e-6, seed=2)
    save_heightfield(clean, folder / "clean.npz")
    save_heightfield(noisy, folder / "noisy.npz")
    return folder


def test_reference_heightfield_is_named_and_changes_the_score(files, tmp_path):
    args = ["--sim", "--stroke", "line", "--heightfield", str(files / "noisy.npz"), "--no-plot"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    own = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert own["reference_heightfield"] is None and "itself" in own["fidelity_reference"]
    assert main(args + ["--out", str(tmp_path / "b"), "--reference-heightfield", str(files / "clean.npz")]) == 0
    ref = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert ref["reference_heightfield"].endswith("clean.npz") and "clean.npz" in ref["fidelity_reference"]
    assert ref["texture_fidelity"] != own["texture_fidelity"] and ref["in_band_force_error_n"] > 0


def test_a_reference_of_another_patch_is_refused(files, tmp_path, capsys):
    other = tmp_path / "other.npz"
    save_heightfield(Heightfield(np.zeros((32, 32), np.float32), (80e-6, 80e-6)), other)
    assert main(["--sim", "--heightfield", str(files / "noisy.npz"), "--reference-heightfield", str(other),
                 "--no-plot", "--out", str(tmp_path / "c"), "--duration-s", "3"]) == 2
    assert "reference heightfield" in capsys.readouterr().err


def test_bandlimit_is_a_deprecated_alias_of_the_tip_radius(files, tmp_path, capsys):
    assert main(["--sim", "--stroke", "line", "--heightfield", str(files / "clean.npz"), "--bandlimit-um", "120",
                 "--no-plot", "--out", str(tmp_path / "d"), "--duration-s", "3"]) == 0
    assert "deprecated" in capsys.readouterr().err
    summary = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert summary["tip_radius_m"] == pytest.approx(120e-6)


def test_bench_noise_exit_status_says_whether_the_bounds_held(files, tmp_path):
    common = ["bench-noise", "--heightfield", str(files / "clean.npz"), "--levels-um", "0", "20", "--quiet"]
    assert main(common + ["--out", str(tmp_path / "ok"), "--min-fidelity", "0.0", "--max-buzz-mn", "1000"]) == 0
    data = json.loads((tmp_path / "ok" / "bench_noise.json").read_text())
    assert len(data["cases"]) == 3 and data["bounds_held"]  # clean (blind, says clean), 20 µm
    assert {p.name for p in (tmp_path / "ok").iterdir()} >= {"bench_noise.md", "bench_noise.json", "bench_noise.png"}
    blind, says, noisy_case = sorted(data["cases"], key=lambda c: (c["level_um"], c["noise"]))
    assert says["noise"] == "none, says clean" and noisy_case["fidelity"] < blind["fidelity"] <= says["fidelity"]
    assert main(common + ["--out", str(tmp_path / "bad"), "--min-fidelity", "1.01"]) == 1


def test_bench_noise_refuses_bad_levels(tmp_path, capsys):
    assert main(["bench-noise", "--levels-um", "-1", "--out", str(tmp_path)]) == 2
    assert "--levels-um" in capsys.readouterr().err
    assert main(["bench-noise", "--jobs", "0", "--out", str(tmp_path)]) == 2
    assert "--jobs" in capsys.readouterr().err


def test_bench_noise_gives_the_same_rows_in_parallel(files, tmp_path):
    common = ["bench-noise", "--heightfield", str(files / "clean.npz"), "--levels-um", "0", "20", "--quiet"]
    for jobs in ("1", "2"):
        assert main(common + ["--out", str(tmp_path / jobs), "--jobs", jobs]) == 0
    one, two = (json.loads((tmp_path / j / "bench_noise.json").read_text())["cases"] for j in ("1", "2"))
    assert one == two and len(one) == 3


def test_sim_stylus_takes_encoder_and_latency_from_its_profile():
    info = load_profile("touch")
    assert info.latency_s == pytest.approx(1e-3) and info.encoder_resolution_m == pytest.approx(55e-6)
    device = open_sim("line", profile="touch", tremor_m=0.0)
    with device:
        readings, truth = [], []
        for _ in range(1500):
            readings.append(device.read().position_m[0])
            truth.append(device.true_position_m[0])
            device.write_force(np.zeros(3))
        assert device.read().velocity_m_s is None  # a raw-encoder device: the servo loop estimates velocity
    readings, truth = np.array(readings), np.array(truth)
    steps = readings / info.encoder_resolution_m
    assert np.allclose(steps, np.round(steps))  # quantised to the Touch's 55 µm
    moving = slice(1000, 1500)
    lagged = np.round(truth[moving.start - 1:moving.stop - 1] / info.encoder_resolution_m) * info.encoder_resolution_m
    assert np.array_equal(readings[moving], lagged)  # each reading is one period (1 ms) late


def test_target_table_says_where_the_targets_hold():
    from palpation.noise_bench import target_rows

    def case(surface, noise, level, fid, buzz, seed=1, speed=10.0):
        return {"surface": f"{surface} 80 µm", "spacing_um": 80.0, "noise": noise, "level_um": level,
                "speed_mm_s": speed, "seed": seed, "fidelity": fid, "buzz_mn": buzz}

    cases = [case("tuning", "correlated", 25.0, 0.80, 0.9), case("held-out", "correlated", 25.0, 0.78, 1.4, 101),
             case("held-out", "correlated", 25.0, 0.70, 0.2, 102), case("tuning", "none, says clean", 0.0, 0.95, 2.0),
             case("held-out", "none, says clean", 0.0, 0.89, 0.1), case("tuning", "correlated", 10.0, 0.1, 9.0)]
    rows = {r["case"]: r for r in target_rows(cases)}
    corr = rows["correlated 25 µm"]
    assert corr["tuning_met"] is True
    assert corr["held-out_fidelity"] == pytest.approx(0.74) and corr["held-out_buzz_mn"] == pytest.approx(0.8)
    assert corr["held-out_met"] is False  # mean fidelity 0.74 < 0.75
    clean = rows["none, says clean"]
    assert clean["tuning_met"] is True and clean["held-out_met"] is False  # buzz is not a target there
    fast = case("tuning", "correlated", 25.0, 0.90, 6.0, speed=40.0)
    assert len(target_rows(cases + [fast])) == len(rows)  # the target table is at 10 mm/s only
    per_speed = [r for r in target_rows(cases + [fast], (10.0, 40.0)) if r["case"] == "correlated 25 µm"]
    assert [(r["speed_mm_s"], r["tuning_met"]) for r in per_speed] == [(10.0, True), (40.0, False)]  # 6 mN buzz
