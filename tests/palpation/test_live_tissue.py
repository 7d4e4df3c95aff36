"""The live session (``palpate view``) renders the tissue it is given, as ``palpate --sim`` does."""

from __future__ import annotations

import numpy as np
import pytest

from depth.estimation.heightfield import Heightfield
from depth.synthetic.skin_model import generate_skin
from devices.base import DeviceInfo, DeviceState, HapticDevice, load_profile
from palpation.live_loop import LiveLoop
from palpation.realtime import ServoSpec


class HeldStylus(HapticDevice):
    """A stylus held still at ``position_m`` (device frame)."""

    def __init__(self, info: DeviceInfo) -> None:
        self._info, self.position_m, self.k = info, np.zeros(3), 0

    @property
    def info(self) -> DeviceInfo:
        return self._info

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def read(self) -> DeviceState:
        self.k += 1
        return DeviceState(self.k * 1e-3, self.position_m.copy(), np.zeros(3))

    def write_force(self, force_n) -> None:
        pass


def _press(hf: Heightfield, tissue, depth_m: float) -> tuple[float, LiveLoop]:
    spec = ServoSpec(device_uri="held", heightfield=("unused", hf.z.shape, "float32"), spacing_m=hf.spacing_m,
                     live_name="unused", tissue=tissue)
    loop = LiveLoop(hf, spec)
    info = load_profile("sim")
    loop.place(info)
    stylus = HeldStylus(info)
    centre = np.array([24 * hf.spacing_m[1], 24 * hf.spacing_m[0], float(hf.z[24, 24]) - depth_m])
    stylus.position_m = loop.to_device(centre)
    loop.attach(stylus)
    force = np.zeros(3)
    for k in range(800):  # the envelope engages only from a light touch: approach from above first
        if k < 50:
            stylus.position_m = loop.to_device(centre + [0.0, 0.0, depth_m + 0.2e-3])
        else:
            stylus.position_m = loop.to_device(centre)
        _, _, force, _, _ = loop.tick(k * 1e-3, 0.0)
    return float(np.linalg.norm(force)), loop


def test_the_live_session_feels_the_tissue_it_is_given():
    skin = generate_skin((48, 48), 60e-6, seed=2)
    hf = Heightfield(skin.height_m, skin.spacing_m)
    rigid, rigid_loop = _press(hf, "rigid", 0.1e-3)
    soft, soft_loop = _press(hf, "skin", 0.1e-3)
    assert rigid_loop.servo.tissue is None and soft_loop.servo.tissue is not None
    assert rigid > 0.05 and 0.0 < soft < 0.8 * rigid, (rigid, soft)


def test_parsed_tissue_parameters_reach_the_loop_without_a_second_read(tmp_path):
    from palpation.tissue import load_tissue

    path = tmp_path / "soft.json"
    path.write_text('{"probe_radius_mm": 2.0}')
    params = load_tissue(path)
    path.unlink()  # a second read of the file (the servo process parsing it again) would now fail
    skin = generate_skin((48, 48), 60e-6, seed=2)
    hf = Heightfield(skin.height_m, skin.spacing_m)
    soft, loop = _press(hf, params, 0.1e-3)
    assert loop.tissue_params is params and loop.servo.tissue is not None
    assert 0.0 < soft


def test_a_bad_tissue_option_is_refused_before_the_loop_runs(tmp_path):
    bad = tmp_path / "t.json"
    bad.write_text("{\"layers\": 3}")
    skin = generate_skin((16, 16), 60e-6, seed=2)
    hf = Heightfield(skin.height_m, skin.spacing_m)
    spec = ServoSpec(device_uri="held", heightfield=("unused", hf.z.shape, "float32"), spacing_m=hf.spacing_m,
                     live_name="unused", tissue=str(bad))
    with pytest.raises(ValueError, match="tissue file"):
        LiveLoop(hf, spec)


def test_palpate_view_refuses_a_bad_tissue_file_before_anything_starts(tmp_path, capsys):
    from palpation.cli import main

    bad = tmp_path / "t.json"
    bad.write_text("{\"layers\": 3}")
    assert main(["view", "--tissue", str(bad), "--screenshot", str(tmp_path / "shot.png")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("palpate: error:") and "tissue file" in err and "Traceback" not in err
    assert not (tmp_path / "shot.png").exists()


def test_a_live_loop_given_its_touchable_heights_does_not_prepare_them_again(monkeypatch):
    """The servo process takes the surface the parent prepared before the start limit counted."""
    import palpation.live_loop
    from palpation.live_loop import prepare_touchable

    hf = Heightfield(generate_skin((48, 48), 80e-6, seed=2).height_m, (80e-6, 80e-6))
    prepared = prepare_touchable(hf)

    def refuse(*_args, **_kwargs):
        raise AssertionError("prepared again in the servo process")

    monkeypatch.setattr(palpation.live_loop, "prepare_touchable", refuse)
    spec = ServoSpec(device_uri="held", heightfield=("unused", hf.z.shape, "float32"), spacing_m=hf.spacing_m,
                     live_name="unused")
    loop = LiveLoop(hf, spec, touchable=prepared)
    loop.place(load_profile("sim"))
    expected = prepared * loop.scene.z_scale + loop.scene.origin_m[2]
    assert np.array_equal(loop.surface.heights, expected)
