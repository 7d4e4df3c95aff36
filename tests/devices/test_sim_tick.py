"""The simulated stylus's plain-float tick is the model of devices.sim, bit for bit.

The reference below is the straightforward form of the model (the hand force of the target
with its tremor, then the substeps), as the stylus computed it before its tick was inlined.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.sim import open_sim


def _reference_advance(stylus, x, v, f, t, dt):
    hp = stylus.hand
    n = hp.substeps
    h = dt / n
    m, b, fc = hp.mass_kg, stylus.info.physical_damping_n_s_per_m, hp.friction_n
    for _ in range(n):
        tx, ty, tz, tvx, tvy, _ = stylus.schedule.at(t)
        if hp.tremor_m > 0:
            amp = hp.tremor_m / 3.0
            tr = [sum(math.sin(w * t + ph) for w, ph in axis) * amp for axis in stylus._tremor]
            tx, ty, tz = tx + tr[0], ty + tr[1], tz + tr[2]
        k, bh = hp.hand_stiffness_n_per_m, hp.hand_damping_n_s_per_m
        hx = k * (tx - x[0]) + bh * (tvx - v[0])
        hy = k * (ty - x[1]) + bh * (tvy - v[1])
        hz = min(max(k * (tz - x[2]), -hp.force_n), hp.lift_force_n) - bh * v[2]
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        fric = fc / math.sqrt(speed * speed + 1e-6)
        for i, (fi, hi) in enumerate(((f[0], hx), (f[1], hy), (f[2], hz))):
            v[i] += (fi + hi - (b + fric) * v[i]) / m * h
        for i in range(3):
            x[i] += v[i] * h
        t += h


@pytest.mark.parametrize("kind", ["raster", "line", "press"])
def test_tick_equals_the_reference_model_bit_for_bit(kind):
    stylus = open_sim(kind, lines=2, seed=3)
    stylus.open()
    rng = np.random.default_rng(7)
    x, v = list(stylus._x), list(stylus._v)
    reference = open_sim(kind, lines=2, seed=3)  # its own schedule pointer for the reference
    ticks = 0
    while not stylus.finished and ticks < 3000:
        force = rng.normal(size=3) * 0.3
        t = stylus.t_s
        _reference_advance(reference, x, v, force.tolist(), t, stylus.period_s)
        stylus.write_force(force)
        ticks += 1
        assert stylus._x == x and stylus._v == v, f"tick {ticks}"
    assert ticks > 1000
    assert stylus.last_force_n.tolist() == force.tolist()


@pytest.mark.parametrize("block", [1, 7])
def test_tremor_blocks_and_odd_periods_keep_the_reference_bits(monkeypatch, block):
    """The tremor is precomputed per block of ticks: any block length, and a tick of another
    period in between (its row computed on its own), give the per-substep sines bit for bit."""
    import devices.sim as sim

    monkeypatch.setattr(sim, "_TREMOR_BLOCK", block)
    stylus = open_sim("raster", lines=2, seed=5)
    stylus.open()
    reference = open_sim("raster", lines=2, seed=5)
    x, v = list(stylus._x), list(stylus._v)
    rng = np.random.default_rng(1)
    for tick in range(60):
        dt = stylus.period_s * (0.5 if tick in (20, 21, 40) else 1.0)
        force = (rng.normal(size=3) * 0.3).tolist()
        _reference_advance(reference, x, v, force, stylus.t_s, dt)
        stylus._f = tuple(force)
        stylus._advance(dt)
        assert stylus._x == x and stylus._v == v, f"tick {tick}"


def test_read_fills_every_field_of_the_device_state():
    """read() builds DeviceState without its generated __init__: every field is set, the
    defaults included (a field added to DeviceState gets its default here too), and the
    state stays frozen."""
    import dataclasses

    from devices.base import DeviceState

    stylus = open_sim("raster", lines=1, seed=2)
    stylus.open()
    stylus.write_force(np.zeros(3))
    state = stylus.read()
    assert type(state) is DeviceState
    names = [f.name for f in dataclasses.fields(DeviceState)]
    assert set(vars(state)) == set(names)
    expected = DeviceState(stylus.t_s, np.array(stylus._out), None)
    for name in names:
        got, want = getattr(state, name), getattr(expected, name)
        assert np.array_equal(got, want) if isinstance(want, np.ndarray) else got == want, name
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.t_s = 1.0
