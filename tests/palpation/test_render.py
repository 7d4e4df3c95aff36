"""The contact model, tick by tick: no clock, no device."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from devices.base import load_profile
from palpation.render import FREE, PassivityWarning, RenderParams, check_params, render_contact
from palpation.surface import Surface

K = 800.0
FRICTIONLESS = RenderParams(stiffness_n_per_m=K, damping_n_s_per_m=0.0, mu_static=0.0, mu_kinetic=0.0)
STILL = (0.0, 0.0, 0.0)


@pytest.fixture
def slope() -> Surface:
    """The plane z = 0.2 x over [-20, 20] mm."""
    x = np.linspace(-0.02, 0.02, 41)  # wide enough that the border's mirror does not reach the middle
    return Surface(np.tile(0.2 * x, (41, 1)), (1e-3, 1e-3), origin=(-0.02, -0.02))


def test_free_space_gives_no_force(flat_surface):
    force, proxy = render_contact(flat_surface, (0.0, 0.0, 1e-4), STILL, FREE, FRICTIONLESS)
    assert force == (0.0, 0.0, 0.0) and not proxy.contact
    assert (proxy.x, proxy.y, proxy.z) == (0.0, 0.0, 1e-4)


def test_press_into_a_flat_surface_is_a_spring(flat_surface):
    force, proxy = render_contact(flat_surface, (0.0, 0.0, -1e-3), STILL, FREE, FRICTIONLESS)
    assert force == pytest.approx((0.0, 0.0, 0.8))
    assert proxy.contact and proxy.z == pytest.approx(0.0)
    spring = K * (np.array([proxy.x, proxy.y, proxy.z]) - np.array([0.0, 0.0, -1e-3]))
    assert np.allclose(spring, force)  # F = K (proxy - p)


def test_force_on_a_slope_is_normal_and_follows_the_slope(slope):
    force, _ = render_contact(slope, (0.0, 0.0, -1e-3), STILL, FREE, FRICTIONLESS)
    fx, fy, fz = force
    assert fx / fz == pytest.approx(-0.2)  # lateral force = -slope * normal load
    assert fy == pytest.approx(0.0, abs=1e-12)
    assert fz == pytest.approx(K * 1e-3)  # vertical penetration spring


def test_normal_force_is_conservative_over_a_closed_loop(slope):
    """Work of the frictionless contact force around a closed path in contact is zero."""
    t = np.linspace(0, 2 * np.pi, 4001)
    path = np.column_stack([0.004 * np.cos(t), 0.003 * np.sin(t), -1e-3 + 0.0005 * np.sin(2 * t)])
    forces = np.array([render_contact(slope, tuple(p), STILL, FREE, FRICTIONLESS)[0] for p in path])
    mid = (forces[1:] + forces[:-1]) / 2
    work = float(np.sum(mid * np.diff(path, axis=0)))
    assert abs(work) < 1e-9


def test_damping_only_dissipates_and_never_pulls(flat_surface):
    params = RenderParams(stiffness_n_per_m=K, damping_n_s_per_m=2.0)
    pressing, _ = render_contact(flat_surface, (0.0, 0.0, -1e-3), (0.0, 0.0, -0.05), FREE, params)
    assert pressing[2] == pytest.approx(0.8 + 0.1)  # resists the motion
    leaving, _ = render_contact(flat_surface, (0.0, 0.0, -1e-4), (0.0, 0.0, 0.5), FREE, params)
    assert leaving[2] == 0.0  # would pull (0.08 - 1.0 N): floored at zero


def test_static_friction_holds_then_slips_on_the_kinetic_cone(flat_surface):
    params = RenderParams(stiffness_n_per_m=K, damping_n_s_per_m=0.0, mu_static=0.4, mu_kinetic=0.2)
    _, proxy = render_contact(flat_surface, (0.0, 0.0, -1e-3), STILL, FREE, params)
    assert proxy.sticking and (proxy.anchor_x, proxy.anchor_y) == (0.0, 0.0)
    # move 0.3 mm sideways: inside the static cone (0.4 * 1 mm) -> held, force pulls back
    force, proxy = render_contact(flat_surface, (3e-4, 0.0, -1e-3), STILL, proxy, params)
    assert proxy.sticking and force[0] == pytest.approx(-K * 3e-4)
    # 0.5 mm: outside -> slips, friction force = mu_k * normal force
    force, proxy = render_contact(flat_surface, (5e-4, 0.0, -1e-3), STILL, proxy, params)
    assert not proxy.sticking
    assert force[0] == pytest.approx(-0.2 * force[2])
    assert proxy.anchor_x == pytest.approx(5e-4 - 0.2e-3)


def test_slip_to_stick_hysteresis(flat_surface):
    params = RenderParams(stiffness_n_per_m=K, damping_n_s_per_m=0.0, mu_static=0.4, mu_kinetic=0.2)
    _, proxy = render_contact(flat_surface, (0.0, 0.0, -1e-3), STILL, FREE, params)
    _, proxy = render_contact(flat_surface, (6e-4, 0.0, -1e-3), STILL, proxy, params)
    assert not proxy.sticking  # anchor at 0.4 mm, 0.2 mm behind
    # back by 0.05 mm: |r| = 0.15 mm, below mu_k d (held) but above the re-stick limit -> still slipping
    _, proxy = render_contact(flat_surface, (5.5e-4, 0.0, -1e-3), STILL, proxy, params)
    restick = math.tan(0.6 * math.atan(0.2)) * 1e-3
    assert 0.15e-3 > restick and not proxy.sticking and proxy.anchor_x == pytest.approx(4e-4)
    # back to 0.05 mm from the anchor: re-sticks
    _, proxy = render_contact(flat_surface, (4.5e-4, 0.0, -1e-3), STILL, proxy, params)
    assert proxy.sticking


def test_friction_force_is_within_the_cone_everywhere(slope, rng):
    params = RenderParams(stiffness_n_per_m=K, mu_static=0.35, mu_kinetic=0.25, damping_n_s_per_m=0.0)
    proxy = FREE
    p = np.array([0.0, 0.0, -1e-3])
    for _ in range(300):
        p = p + rng.normal(0, 2e-4, 3) * (1, 1, 0.2)
        p[2] = min(p[2], slope.height(p[0], p[1]) - 1e-4)
        force, proxy = render_contact(slope, tuple(p), STILL, proxy, params)
        friction = math.hypot(proxy.anchor_x - p[0], proxy.anchor_y - p[1]) * K
        assert friction <= 0.35 * K * proxy.depth_m * (1 + 1e-9)


def test_viscous_term_opposes_tangential_motion(flat_surface):
    params = RenderParams(stiffness_n_per_m=K, damping_n_s_per_m=0.0, mu_static=0.0, mu_kinetic=0.0,
                          viscous_n_s_per_m=2.0)
    force, _ = render_contact(flat_surface, (0.0, 0.0, -1e-3), (0.01, 0.0, 0.0), FREE, params)
    assert force[0] == pytest.approx(-0.02)


def test_parameters_are_checked_against_the_device():
    touch = load_profile("touch")
    with pytest.raises(ValueError, match="exceeds the 3D Systems Touch's maximum of 400 N/m"):
        check_params(RenderParams(stiffness_n_per_m=800.0), touch)
    with pytest.raises(ValueError, match="damping"):
        check_params(RenderParams(stiffness_n_per_m=100.0, damping_n_s_per_m=10.0), touch)
    with pytest.warns(PassivityWarning, match="passivity bound"):
        messages = check_params(RenderParams(stiffness_n_per_m=400.0, damping_n_s_per_m=0.3), touch)
    assert "lower the stiffness" in messages[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_params(RenderParams(), load_profile("sim")) == []  # the defaults are passive on sim


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="stiffness_n_per_m"):
        RenderParams(stiffness_n_per_m=0.0)
    with pytest.raises(ValueError, match="mu_kinetic"):
        RenderParams(mu_static=0.2, mu_kinetic=0.3)
    with pytest.raises(ValueError, match="damping_n_s_per_m"):
        RenderParams(damping_n_s_per_m=float("nan"))


@pytest.fixture(scope="module")
def wavy() -> Surface:
    """A furrowed surface (0.3 mm waves, 60 µm deep, slopes up to ~1.3) over 8 mm."""
    x = np.arange(160) * 5e-5
    xx, yy = np.meshgrid(x, x)
    z = 3e-5 * (np.sin(2 * np.pi * xx / 3e-4) + np.sin(2 * np.pi * (0.6 * xx + 0.8 * yy) / 4.5e-4))
    return Surface(z, (5e-5, 5e-5))


@settings(max_examples=60, deadline=None)
@given(x=st.floats(1e-3, 7e-3), y=st.floats(1e-3, 7e-3), depth=st.floats(1e-5, 2e-3),
       angle=st.floats(0, 2 * np.pi), dz=st.floats(-1, 1))
def test_no_force_jump_for_a_small_stylus_motion(wavy, x, y, depth, angle, dz):
    """Frictionless: moving the stylus 1 µm changes the force by at most K x 1 µm x (1 + slope^2
    + depth x curvature) -- no jumps, however deep the stylus is under a furrow."""
    z = wavy.height(x, y) - depth
    step = 1e-6 * np.array([np.cos(angle), np.sin(angle), dz]) / np.sqrt(1 + dz * dz)
    f0, _ = render_contact(wavy, (x, y, z), STILL, FREE, FRICTIONLESS)
    f1, _ = render_contact(wavy, (x + step[0], y + step[1], z + step[2]), STILL, FREE, FRICTIONLESS)
    if min(f0[2], f1[2]) <= 0:
        return  # touched the surface's edge of contact
    curvature = 2 * 3e-5 * (2 * np.pi / 3e-4) ** 2
    bound = K * 1e-6 * (1 + 1.4**2 + 2 * depth * curvature * 1.4 + 1)
    assert np.linalg.norm(np.subtract(f1, f0)) <= bound
