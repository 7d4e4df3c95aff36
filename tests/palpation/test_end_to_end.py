"""End to end on a small case: generated light field -> palpate depth -> palpate --sim on estimate and truth."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from depth.bench.sample_assets import SAMPLE_SYNTH_CONFIG
from depth.estimation.heightfield import Heightfield, load_heightfield, save_heightfield
from palpation.end_to_end import compare_runs, prepare_chain

#: The bundled sample's realistic camera (depth.synthetic.camera: 1.4° between views, 80 µm pixels,
#: 3.27 mm of height per pixel of disparity), smaller.
SMALL = replace(SAMPLE_SYNTH_CONFIG, shape=(64, 64), seed=77)
#: Lateral-force correlation bound (measured 0.514 on this case with the default depth pipeline at the end of
#: round 2; the mirrored control 0.281).
MIN_CORRELATION = 0.45


def test_lateral_force_on_the_estimate_follows_that_on_the_truth(tmp_path):
    chain = prepare_chain(SMALL, tmp_path)
    assert chain["estimate_has_z_std_m"]  # the depth pipeline writes z_std_m, the renderer uses it
    result = compare_runs(chain, tmp_path, "raster", 10.0, blind=False)
    assert result["lateral_force_correlation"] >= MIN_CORRELATION
    # the run on the estimate names the truth it was scored against
    summary = json.loads((tmp_path / "run-estimate" / "summary.json").read_text())
    assert summary["reference_heightfield"].endswith("truth.npz")
    assert "reference heightfield" in summary["fidelity_reference"]
    truth = json.loads((tmp_path / "run-truth" / "summary.json").read_text())
    assert truth["reference_heightfield"] is None and "itself" in truth["fidelity_reference"]
    # the bound can fail: the same estimate mirrored (same relief statistics, wrong place) falls below it
    est = load_heightfield(chain["paths"]["estimate"])
    mirrored = Heightfield(np.ascontiguousarray(est.z[:, ::-1]), est.spacing_m, est.metadata,
                           z_std_m=np.ascontiguousarray(est.z_std_m[:, ::-1]))
    wrong = dict(chain, paths=dict(chain["paths"], estimate=str(save_heightfield(mirrored, tmp_path / "mirrored.npz"))))
    control = compare_runs(wrong, tmp_path / "control", "raster", 10.0, blind=False)
    assert control["lateral_force_correlation"] < MIN_CORRELATION
