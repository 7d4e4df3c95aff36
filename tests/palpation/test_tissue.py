"""The soft-tissue law: J-curve, creep and relaxation, inclusions, passivity, slope clamp, tissue files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from depth.estimation.heightfield import load_heightfield
from devices.base import load_profile
from palpation.metrics import contact_work
from palpation.press_grid import footprint_auc, press_grid
from palpation.render import FREE, RenderParams, render_contact
from palpation.samples import sample_heightfield_path
from palpation.scene import build_surface, place_heightfield
from palpation.servo import _lost
from palpation.simulate import place_tissue, simulate
from palpation.tissue import (MAX_TISSUE_FILE_BYTES, Inclusion, TissueFileError, TissueParams, build_tissue,
                              force_at_indentation, load_tissue, parse_tissue, tissue_response)

CENTRE_MM = (5.08, 5.08)  # the bundled 10.16 mm patch's centre
AWAY_MM = (2.0, 2.0)


@pytest.fixture(scope="module")
def hf():
    return load_heightfield(sample_heightfield_path())


@pytest.fixture(scope="module")
def held_press(hf):
    """A 1 N press of the simulated stylus on the bundled skin, held 2 s."""
    return simulate(hf, "press", tissue=TissueParams(), at_mm=AWAY_MM, hold_s=2.0)


def _indentation_mm(trace):
    return (trace["proxy_z_m"] - trace["device_z_m"]) * 1e3


def test_loading_exponent_of_a_press_is_a_j_curve(held_press):
    trace = held_press.trace
    force, depth = trace["force_z_n"], _indentation_mm(trace)
    peak = int(np.argmax(force))
    loading = (np.arange(len(force)) < peak) & (force > 0.1) & (force < 0.9) & (trace["contact"] > 0)
    exponent = np.polyfit(np.log(depth[loading]), np.log(force[loading]), 1)[0]
    assert loading.sum() > 20
    assert exponent >= 1.3


def test_creep_under_a_held_force_of_1_n(hf):
    """Over the 1.5 s hold the hand presses with its 1 N limit (its own damping takes a little
    of it while the skin sinks) and the indentation keeps growing."""
    sim = simulate(hf, "press", tissue=TissueParams(), at_mm=AWAY_MM, hold_s=1.5)
    trace, schedule = sim.trace, sim.device.schedule
    t, depth = trace["t_s"], _indentation_mm(trace)
    k0, k1 = int(np.searchsorted(t, schedule.work_start_s)), int(np.searchsorted(t, schedule.work_end_s)) - 1
    assert schedule.work_end_s - schedule.work_start_s == pytest.approx(1.5)
    assert float(np.min(trace["force_z_n"][k0:k1])) > 0.85 and float(np.max(trace["force_z_n"][k0:k1])) < 1.05
    assert np.all(np.diff(depth[k0:k1]) > -1e-4)  # it only sinks
    assert depth[k1] / depth[k0] - 1.0 >= 0.05


def test_relaxation_under_a_held_indentation_tick_by_tick():
    tissue = build_tissue(TissueParams(), 4.0, load_profile("sim"))
    e = 8e-3  # device metres (2 mm of skin at z_scale 4)
    state = tissue.rest
    forces = []
    for _ in range(6000):  # 6 s: twelve of the slow arm's time constants
        f, _, _, state, _ = tissue_response(tissue, 0.0, 0.0, e, state)
        forces.append(f)
    forces = np.array(forces)
    assert np.all(np.diff(forces) <= 1e-15)  # relaxes, never springs back
    relaxed = tissue_response(tissue, 0.0, 0.0, e, tuple(e for _ in state))[0]
    assert forces[-1] == pytest.approx(relaxed, rel=1e-3)  # to the equilibrium arm g_inf F_e
    assert forces[-1] / forces[0] < 0.6


def test_inclusion_reduces_the_indentation_at_1_n_by_a_quarter(hf):
    tissue = TissueParams(inclusions=(Inclusion(*CENTRE_MM, depth_mm=1.5, radius_mm=1.5, stiffness_ratio=5.0),))
    depth = {}
    for name, at in (("over", CENTRE_MM), ("away", AWAY_MM)):
        sim = simulate(hf, "press", tissue=tissue, at_mm=at, hold_s=1.5)
        end = sim.device.schedule.work_end_s
        tail = (sim.trace["t_s"] > end - 0.05) & (sim.trace["t_s"] < end)
        assert abs(float(np.mean(sim.trace["force_z_n"][tail])) - 1.0) < 0.02
        depth[name] = float(np.mean(_indentation_mm(sim.trace)[tail]))
    assert 1.0 - depth["over"] / depth["away"] >= 0.25


def test_press_grid_finds_the_inclusion(hf):
    inclusion = Inclusion(4.0, 6.0, depth_mm=1.5, radius_mm=1.5, stiffness_ratio=5.0)
    smap = press_grid(hf, TissueParams(inclusions=(inclusion,)), grid=5,
                      hover_s=0.15, approach_s=0.25, hold_s=0.3, lift_s=0.15)
    assert smap.faults == 0 and np.all(np.isfinite(smap.stiffness_n_per_mm))
    assert footprint_auc(smap, inclusion) >= 0.9


def test_a_press_cycle_does_no_net_work_on_the_stylus(held_press):
    assert contact_work(held_press.trace, held_press.scene) <= 0.0


def test_the_law_is_passive_over_closed_cycles_tick_by_tick(hf):
    """Press and release (and slide across an inclusion) with the tissue's own states: the work
    the law does on the stylus over the closed cycle is never positive."""
    params = TissueParams(inclusions=(Inclusion(*CENTRE_MM),))
    scene = place_heightfield(hf, load_profile("sim"))
    tissue = place_tissue(params, hf, scene)
    x0, y0 = scene.to_device([CENTRE_MM[0] * 1e-3 - 1.5e-3, CENTRE_MM[1] * 1e-3, 0.0])[:2]
    n = 2000
    phase = np.linspace(0.0, 2.0 * np.pi, n)
    e_path = 12e-3 * np.sin(phase / 2.0) ** 2  # 0 -> 12 mm -> 0
    x_path = x0 + 6e-3 * np.sin(phase)  # across the inclusion and back
    state, work = tissue.rest, 0.0
    previous = None
    for x, e in zip(x_path, e_path):
        f, fx, _, state, _ = tissue_response(tissue, float(x), float(y0), float(e), state) if e > 0 else (
            0.0, 0.0, 0.0, state, 0.0)
        if previous is not None:  # force held over the step, as the zero-order hold does
            px, pe, pf, pfx = previous
            work += pf * (-(e - pe)) + pfx * (x - px)  # the stylus moves down by +e
        previous = (x, e, f, fx)
    assert work <= 1e-9


def test_the_slope_never_exceeds_the_device_bounds(hf):
    """A hard, shallow nodule on a Touch (400 N/m, 0.3 N s/m): the raw law is far stiffer; the
    tables, and the force the law returns, are not."""
    info = load_profile("touch")
    params = TissueParams(inclusions=(Inclusion(*CENTRE_MM, depth_mm=1.0, radius_mm=1.0, stiffness_ratio=50.0),))
    scene = place_heightfield(hf, info)
    tissue = place_tissue(params, hf, scene, "touch")
    bound = 2.0 * (info.physical_damping_n_s_per_m - tissue.max_damping_n_s_per_m) / info.period_s
    assert tissue.max_slope_n_per_m <= min(info.max_stiffness_n_per_m, bound) + 1e-9
    delta = np.linspace(0, 4e-3, 200)
    raw = force_at_indentation(params, delta, *CENTRE_MM)
    assert np.max(np.diff(raw) / np.diff(delta * scene.z_scale)) > 2 * tissue.max_slope_n_per_m  # would break it
    for table in tissue.force_n:
        assert np.max(np.diff(table)) / tissue.step_m <= tissue.max_slope_n_per_m * (1 + 1e-9)
    x, y = scene.to_device([CENTRE_MM[0] * 1e-3, CENTRE_MM[1] * 1e-3, 0.0])[:2]
    e = np.linspace(1e-5, 20e-3, 4001)
    f = [tissue_response(tissue, float(x), float(y), float(v), tissue.rest)[0] for v in e]
    assert np.max(np.diff(f) / np.diff(e)) <= tissue.max_slope_n_per_m * (1 + 1e-6)


def test_texture_gain_falls_as_the_skin_is_pressed(hf):
    scene = place_heightfield(hf, load_profile("sim"))
    surface = build_surface(hf, scene)
    tissue = place_tissue(TissueParams(), hf, scene)
    params = RenderParams()
    ys, xs = np.mgrid[2e-3:8e-3:9j, 2e-3:8e-3:9j]
    ratios = []
    for depth_m in (0.4e-3, 4e-3, 12e-3):  # device frame
        r = []
        for x, y in zip(xs.ravel(), ys.ravel()):
            px, py, _ = scene.to_device([x, y, 0.0])
            h = surface.height_gradient(px, py)[0]
            force, _ = render_contact(surface, (px, py, h - depth_m), (0.0, 0.0, 0.0), FREE, params, tissue)
            r.append(math.hypot(force[0], force[1]) / force[2])
        ratios.append(float(np.mean(r)))
    assert ratios[0] > ratios[1] > ratios[2]
    assert ratios[2] < 0.2 * ratios[0]


def test_viscoelastic_state_is_kept_across_a_fault_and_counted_by_the_observer(hf):
    from palpation.servo import ServoLoop, SimulatedClock
    from palpation.simulate import stroke_device

    sim = simulate(hf, "press", tissue=TissueParams(), at_mm=AWAY_MM, hold_s=1.0)
    # Drive a fresh loop into the press and stop while it is held.
    device = stroke_device(sim.surface, sim.scene, hf, "press", at_mm=AWAY_MM, tissue=TissueParams(), hold_s=1.0)
    with device:
        loop = ServoLoop(device, sim.surface, scene=sim.scene, tissue=sim.tissue)
        loop.run(SimulatedClock(), max_ticks=1400)
        proxy = loop.proxy
        assert proxy.contact and len(proxy.viscous_m) == 2 and max(proxy.viscous_m) > 0
        assert loop.passivity.stored_j == proxy.stored_j > 0
        elastic_only = tissue_response(sim.tissue, proxy.x, proxy.y, proxy.depth_m,
                                       tuple(proxy.depth_m for _ in proxy.viscous_m))[4]
        assert proxy.stored_j > elastic_only  # the Prony arms' energy is counted
    lost = _lost(proxy)
    assert not lost.contact and lost.viscous_m == proxy.viscous_m  # the skin does not forget
    assert _lost(proxy._replace(viscous_m=(math.nan, 0.0))) == FREE
    assert _lost(FREE) == FREE  # the rigid wall's fault path is unchanged


def test_simulated_tissue_runs_are_deterministic(hf):
    params = TissueParams(inclusions=(Inclusion(*CENTRE_MM),))
    a = simulate(hf, "line", tissue=params, at_mm=(3.0, 5.0), seed=3, duration_s=2.0)
    b = simulate(hf, "line", tissue=params, at_mm=(3.0, 5.0), seed=3, duration_s=2.0)
    assert a.trace.data.tobytes() == b.trace.data.tobytes()


# -- the tissue file ------------------------------------------------------------------------------

def test_absent_fields_take_the_defaults(tmp_path):
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"layers": {"dermis": {"thickness_mm": 2.0}},
                                "inclusions": [{"x_mm": 1, "y_mm": 2}]}))
    params = load_tissue(path)
    default = TissueParams()
    assert params.layers[1].thickness_mm == 2.0 and params.layers[1].modulus_kpa == default.layers[1].modulus_kpa
    assert params.layers[0] == default.layers[0] and params.layers[2] == default.layers[2]
    inc = params.inclusions[0]
    assert (inc.x_mm, inc.y_mm, inc.depth_mm, inc.radius_mm, inc.stiffness_ratio) == (1.0, 2.0, 1.5, 1.5, 5.0)
    assert params.prony == default.prony and params.probe_radius_mm == default.probe_radius_mm


@pytest.mark.parametrize("data, field", [
    ({"layers": {"dermis": {"thickness_mm": -1}}}, "layers.dermis.thickness_mm"),
    ({"layers": {"dermis": {"modulus_kpa": "soft"}}}, "layers.dermis.modulus_kpa"),
    ({"layers": {"muscle": {}}}, "layers.muscle"),
    ({"inclusions": [{"x_mm": 1}]}, "inclusions[0].y_mm"),
    ({"inclusions": [{"x_mm": 1, "y_mm": 1, "radius_mm": 0}]}, "radius_mm"),
    ({"inclusions": [{"x_mm": 1, "y_mm": 1, "depth_mm": 0.5, "radius_mm": 1}]}, "depth_mm"),
    ({"inclusions": [{"x_mm": 1, "y_mm": 1, "size": 1}]}, "inclusions[0].size"),
    ({"inclusions": [{"x_mm": 1, "y_mm": 1, "depth_mm": 4, "radius_mm": 2}]}, "inclusions[0]"),
    ({"prony": [{"fraction": 0.7, "tau_s": 0.1}, {"fraction": 0.5, "tau_s": 1}]}, "prony"),
    ({"prony": [{"fraction": 0.2, "tau_s": -1}]}, "prony[0].tau_s"),
    ({"probe_radius_mm": math.inf}, "probe_radius_mm"),
    ({"stiffnes": 1}, "stiffnes"),
])
def test_a_bad_tissue_file_is_refused_in_one_line_naming_the_field(tmp_path, data, field):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(TissueFileError) as info:
        load_tissue(path)
    message = str(info.value)
    assert field in message and str(path) in message and "\n" not in message


def test_tissue_file_size_is_checked_before_parsing(tmp_path):
    path = tmp_path / "big.json"
    path.write_text("[" + " " * (MAX_TISSUE_FILE_BYTES + 10) + "]")
    with pytest.raises(TissueFileError, match="byte limit"):
        load_tissue(path)
    (tmp_path / "broken.json").write_text("{\"layers\": ")
    with pytest.raises(TissueFileError, match="not JSON"):
        load_tissue(tmp_path / "broken.json")
    with pytest.raises(TissueFileError, match="cannot read"):
        load_tissue(tmp_path / "missing.json")
    with pytest.raises(TissueFileError, match="JSON object"):
        parse_tissue([1, 2])


def test_palpate_options_tissue_at_and_press_grid(tmp_path, capsys):
    from palpation.cli import main

    out = tmp_path / "rigid"
    assert main(["--sim", "--tissue", "rigid", "--stroke", "line", "--at", "1.5,5", "--duration-s", "2.5",
                 "--no-plot", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["texture_fidelity"] > 0.5  # today's wall keeps its texture
    path = tmp_path / "nodule.json"
    path.write_text(json.dumps({"inclusions": [{"x_mm": 5.08, "y_mm": 5.08}]}))
    grid = tmp_path / "grid"
    assert main(["--sim", "--tissue", str(path), "--stroke", "press-grid", "--grid", "2", "--out", str(grid)]) == 0
    with np.load(grid / "stiffness_map.npz") as data:
        assert data["stiffness_n_per_mm"].shape == (2, 2)
    assert (grid / "stiffness_map.png").stat().st_size > 0
    capsys.readouterr()
    assert main(["--sim", "--at", "5", "--out", str(tmp_path / "x")]) == 2
    assert "--at" in capsys.readouterr().err


def test_the_viewer_shows_the_inclusions_of_a_tissue_file(tmp_path):
    from palpation.viewer.inclusions import INCLUSION_TINT, SKIN_TONE, inclusion_albedo

    path = tmp_path / "t.json"
    path.write_text(json.dumps({"inclusions": [{"x_mm": 2.0, "y_mm": 1.0, "radius_mm": 0.5, "depth_mm": 1.0}]}))
    params = load_tissue(path)
    img = inclusion_albedo((40, 60), (50e-6, 50e-6), params.inclusions, slab_mm=params.thickness_mm)
    assert img.shape == (40, 60, 3)
    centre = img[20, 40]  # y = 1.0 mm, x = 2.0 mm
    assert np.linalg.norm(centre - np.array(INCLUSION_TINT)) < np.linalg.norm(centre - np.array(SKIN_TONE))
    assert np.allclose(img[2, 2], SKIN_TONE)


class _NanOnce:
    """A simulated stylus whose position reads NaN once, at tick ``at`` (fault injection)."""

    def __init__(self, inner, at: int):
        self.inner, self.at, self.reads = inner, at, 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def read(self):
        from devices.base import DeviceState

        state = self.inner.read()
        self.reads += 1
        if self.reads == self.at:
            return DeviceState(state.t_s, np.full(3, np.nan), state.velocity_m_s, state.buttons)
        return state


def test_a_nan_trip_mid_press_keeps_the_skin_state_and_the_envelope_re_engages(hf):
    from palpation.servo import ServoLoop, SimulatedClock
    from palpation.simulate import stroke_device

    scene = place_heightfield(hf, load_profile("sim"))
    surface = build_surface(hf, scene)
    tissue = place_tissue(TissueParams(), hf, scene)
    device = stroke_device(surface, scene, hf, "press", at_mm=AWAY_MM, tissue=TissueParams(), hold_s=1.0)
    with device:
        faulty = _NanOnce(device, at=1300)
        loop = ServoLoop(faulty, surface, scene=scene, tissue=tissue)
        clock = SimulatedClock()
        clock.start()
        for _ in range(1299):
            loop.step(*clock.wait())
        before = loop.proxy
        assert before.contact and max(before.viscous_m) > 0
        loop.step(*clock.wait())  # the NaN tick
        assert loop.nan_trips == 1 and loop.last_tick.force_n == (0.0, 0.0, 0.0)
        assert not loop.proxy.contact and loop.proxy.viscous_m == before.viscous_m
        loop.step(*clock.wait())  # the next tick carries on from the kept state
        assert loop.proxy.contact and loop.proxy.viscous_m != loop.tissue.rest
        assert not loop.safety.engaged  # deep in the skin: the engage rule holds the force at zero


def test_a_new_height_gain_retabulates_from_the_cached_node_law_to_the_same_tables():
    from palpation.tissue import _node_force

    params = TissueParams(inclusions=(Inclusion(x_mm=1.0, y_mm=1.0, radius_mm=0.5, depth_mm=1.0),))
    info = load_profile("sim")
    _node_force.cache_clear()
    fresh_1 = build_tissue(params, 1.0, info, extent_m=(3e-3, 3e-3), max_nodes=8)  # uncached references
    _node_force.cache_clear()
    fresh_2 = build_tissue(params, 2.0, info, extent_m=(3e-3, 3e-3), max_nodes=8)
    hits_before = _node_force.cache_info().hits
    cached_1 = build_tissue(params, 1.0, info, extent_m=(3e-3, 3e-3), max_nodes=8)  # served by gain 2.0's cache
    assert _node_force.cache_info().hits > hits_before  # the kernel was not integrated again
    for cached, fresh in ((cached_1, fresh_1), (build_tissue(params, 2.0, info, extent_m=(3e-3, 3e-3), max_nodes=8),
                                                fresh_2)):
        assert cached.force_n == fresh.force_n and cached.energy_j == fresh.energy_j
        assert cached.step_m == fresh.step_m
    assert fresh_1.step_m != fresh_2.step_m  # the gain does change the tables
