"""Contact model: god-object proxy on a heightfield, spring + dissipative damping, Coulomb friction.

The model is one pure function, :func:`render_contact`: (surface, device position and
velocity, previous proxy, parameters) -> (force, new proxy).  No clock, no device, no state
outside its arguments, so it can be tested tick by tick.  Everything is in the device frame
(metres, newtons, seconds).

Algorithm (one tick)
--------------------
1. **Free space.**  If the device point ``p`` is above the surface at its own (x, y), there is
   no contact: the proxy is at ``p`` and the force is zero.
2. **Frictionless proxy** ``q0``: the surface point closest to ``p`` (two Gauss-Newton steps on
   ``|p - (u, v, h(u, v))|^2`` from the device's (x, y)).  The penetration depth is
   ``d = |p - q0|``.
3. **Friction cone** (CHAI3D's finger proxy; Coulomb static/kinetic with hysteresis).  The
   previous proxy, re-projected onto the surface, is the stick candidate ``s``.  With ``n`` the
   surface normal at ``s`` and ``r = s - p`` split into normal part ``r_n`` and tangential part
   ``r_t``, the cone angle is ``theta = atan(|r_t| / r_n)``.

   * sticking: the proxy stays at ``s`` while ``theta <= atan(mu_static)``; beyond it slips;
   * slipping: the proxy is dragged so that it sits on the kinetic cone's rim, at tangential
     distance ``mu_kinetic * d`` from ``q0`` towards ``s``, whenever ``theta > atan(mu_kinetic)``;
     it re-sticks once ``theta < restick_fraction * atan(mu_kinetic)``.

4. **Force** ``F = K (proxy - p)`` (spring, normal and friction parts together) ``- B (v.n) n``
   (normal damping) ``- b_v v_t`` (optional viscous friction, tangential).  The normal
   component is floored at zero: the surface pushes, never pulls, so the damping only ever
   removes energy.

The surface is a :class:`~palpation.surface.Surface` (C2 spline of a denoised, band-limited
heightfield): its normals vary smoothly, which is this model's force shading.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from typing import NamedTuple

from devices.base import DeviceInfo
from palpation.surface import Surface

__all__ = ["RenderParams", "Proxy", "FREE", "render_contact", "check_params", "PassivityWarning"]


class PassivityWarning(UserWarning):
    """Rendering parameters that break a stability bound of the device (rendering still runs)."""


@dataclass(frozen=True)
class RenderParams:
    """Parameters of the contact model, device frame, SI units.

    Parameters
    ----------
    stiffness_n_per_m : float
        Virtual wall stiffness ``K`` (default 800 N/m = 0.8 N/mm, the upper end of the
        0.3-0.9 N/mm range in which sampled textures render without buzz at 1 kHz; Choi & Tan 2004).
    damping_n_s_per_m : float
        Normal damping ``B`` in contact (default 0.3 N s/m).  Only the normal velocity is
        damped and the normal force never turns negative, so it is dissipative.
    mu_static, mu_kinetic : float
        Coulomb friction coefficients of stylus tip on skin (defaults 0.35 and 0.25).
    restick_fraction : float
        A slipping proxy sticks again when the cone angle falls below this fraction of
        ``atan(mu_kinetic)`` (default 0.6, as CHAI3D).
    viscous_n_s_per_m : float
        Optional tangential viscous friction ``b_v`` (default 0).
    """

    stiffness_n_per_m: float = 800.0
    damping_n_s_per_m: float = 0.3
    mu_static: float = 0.35
    mu_kinetic: float = 0.25
    restick_fraction: float = 0.6
    viscous_n_s_per_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("stiffness_n_per_m", "damping_n_s_per_m", "mu_static", "mu_kinetic",
                     "restick_fraction", "viscous_n_s_per_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"RenderParams.{name} must be a finite number >= 0, got {value!r}")
        if self.stiffness_n_per_m <= 0:
            raise ValueError(f"RenderParams.stiffness_n_per_m must be positive, got {self.stiffness_n_per_m!r}")
        if self.mu_kinetic > self.mu_static:
            raise ValueError(
                f"RenderParams.mu_kinetic ({self.mu_kinetic}) must not exceed mu_static ({self.mu_static})"
            )
        if self.restick_fraction > 1:
            raise ValueError(f"RenderParams.restick_fraction must be in [0, 1], got {self.restick_fraction!r}")

    def with_changes(self, **changes: float) -> "RenderParams":
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


def check_params(params: RenderParams, info: DeviceInfo, period_s: float | None = None) -> list[str]:
    """Check ``params`` against a device profile; refuse the unsafe, warn about the risky.

    Raises ``ValueError`` when the stiffness exceeds the device's ``max_stiffness_n_per_m`` or
    the damping its ``damping_n_s_per_m``.  Returns (and emits as :class:`PassivityWarning`)
    the messages for a violated passivity bound: the device's physical damping ``b`` must
    exceed ``K T / 2 + |B|`` (Colgate & Schenkel 1997), ``T`` the servo period.
    """
    period = info.period_s if period_s is None else float(period_s)
    k, b_virtual = params.stiffness_n_per_m, params.damping_n_s_per_m
    if k > info.max_stiffness_n_per_m:
        raise ValueError(
            f"stiffness {k:g} N/m ({k / 1000:g} N/mm) exceeds the {info.name}'s maximum of "
            f"{info.max_stiffness_n_per_m:g} N/m; choose at most {info.max_stiffness_n_per_m / 1000:g} N/mm"
        )
    if b_virtual + params.viscous_n_s_per_m > info.damping_n_s_per_m:
        raise ValueError(
            f"damping {b_virtual + params.viscous_n_s_per_m:g} N s/m exceeds the {info.name}'s maximum of "
            f"{info.damping_n_s_per_m:g} N s/m"
        )
    messages = []
    bound = k * period / 2.0 + b_virtual
    if info.physical_damping_n_s_per_m <= bound:
        messages.append(
            f"passivity bound violated on {info.name}: physical damping {info.physical_damping_n_s_per_m:g} N s/m "
            f"<= K T/2 + |B| = {bound:.3g} N s/m (K {k:g} N/m, T {period * 1e3:g} ms, B {b_virtual:g} N s/m); "
            f"the contact may buzz or oscillate -- lower the stiffness below "
            f"{max(0.0, 2 * (info.physical_damping_n_s_per_m - b_virtual) / period):.0f} N/m"
        )
    for message in messages:
        warnings.warn(message, PassivityWarning, stacklevel=2)
    return messages


class Proxy(NamedTuple):
    """The god-object proxy after a tick (device frame, metres).

    ``contact``: whether the proxy is held on the surface; ``sticking``: friction state
    (True = static friction holds it); ``depth_m``: penetration depth ``|p - q0|``.
    """

    x: float
    y: float
    z: float
    contact: bool = False
    sticking: bool = False
    depth_m: float = 0.0


#: A proxy that is not in contact (the state before the first tick).
FREE = Proxy(0.0, 0.0, 0.0, False, False, 0.0)

_ZERO = (0.0, 0.0, 0.0)


def _closest_point(surface: Surface, px: float, py: float, pz: float) -> tuple[float, float, float, float, float]:
    """Surface point closest to ``p``: two Gauss-Newton steps from ``p``'s (x, y).

    Returns ``(u, v, h, hx, hy)`` at the result.
    """
    u, v = px, py
    h, hx, hy = surface.height_gradient(u, v)
    for _ in range(2):
        e = h - pz
        gx = (u - px) + e * hx
        gy = (v - py) + e * hy
        # (I + a a^T)^-1 g with a = (hx, hy)
        ag = (hx * gx + hy * gy) / (1.0 + hx * hx + hy * hy)
        u -= gx - hx * ag
        v -= gy - hy * ag
        h, hx, hy = surface.height_gradient(u, v)
    return u, v, h, hx, hy


def render_contact(surface: Surface, position_m: tuple[float, float, float],
                   velocity_m_s: tuple[float, float, float], previous: Proxy,
                   params: RenderParams) -> tuple[tuple[float, float, float], Proxy]:
    """One tick of the contact model (see the module docstring).

    Parameters
    ----------
    surface : Surface
        The touchable surface in the device frame.
    position_m, velocity_m_s : 3 floats
        Device point and its velocity, device frame (m, m/s).
    previous : Proxy
        The proxy returned by the previous tick (:data:`FREE` at start).
    params : RenderParams

    Returns
    -------
    force_n : (fx, fy, fz) floats, newtons, to command on the device
    proxy : Proxy, to pass in at the next tick
    """
    px, py, pz = position_m
    h_here = surface.height_gradient(px, py)[0]
    if pz >= h_here:
        return _ZERO, Proxy(px, py, pz, False, False, 0.0)

    # Frictionless proxy and penetration depth.
    u0, v0, h0, _, _ = _closest_point(surface, px, py, pz)
    depth = math.sqrt((u0 - px) ** 2 + (v0 - py) ** 2 + (h0 - pz) ** 2)

    sticking = previous.sticking
    if previous.contact:
        sx, sy = previous.x, previous.y
    else:  # entering contact: start at the frictionless point, stuck
        sx, sy = u0, v0
        sticking = True
    hs, hsx, hsy = surface.height_gradient(sx, sy)
    inv_norm = 1.0 / math.sqrt(1.0 + hsx * hsx + hsy * hsy)
    nx, ny, nz = -hsx * inv_norm, -hsy * inv_norm, inv_norm
    rx, ry, rz = sx - px, sy - py, hs - pz
    r_n = rx * nx + ry * ny + rz * nz
    tx, ty, tz = rx - r_n * nx, ry - r_n * ny, rz - r_n * nz
    r_t = math.sqrt(tx * tx + ty * ty + tz * tz)

    mu_s, mu_k = params.mu_static, params.mu_kinetic
    if r_n <= 0.0:
        hold = False
    elif sticking:
        hold = r_t <= mu_s * r_n
        sticking = hold
    else:
        hold = r_t <= mu_k * r_n
        if r_t < math.tan(params.restick_fraction * math.atan(mu_k)) * r_n:
            sticking = True

    if hold:
        qx, qy, qz = sx, sy, hs
    else:
        sticking = False
        # Drag to the kinetic cone's rim: from q0 towards s by mu_k * depth (tangent plane at q0).
        dx, dy = sx - u0, sy - v0
        lateral = math.sqrt(dx * dx + dy * dy)
        reach = mu_k * depth
        if lateral > reach and lateral > 0.0:
            f = reach / lateral
            qx, qy = u0 + dx * f, v0 + dy * f
            qz = surface.height_gradient(qx, qy)[0]
        else:
            qx, qy, qz = sx, sy, hs
        hq, hqx, hqy = qz, *surface.height_gradient(qx, qy)[1:]
        inv_norm = 1.0 / math.sqrt(1.0 + hqx * hqx + hqy * hqy)
        nx, ny, nz = -hqx * inv_norm, -hqy * inv_norm, inv_norm

    k = params.stiffness_n_per_m
    fx, fy, fz = k * (qx - px), k * (qy - py), k * (qz - pz)
    vx, vy, vz = velocity_m_s
    v_n = vx * nx + vy * ny + vz * nz
    f_n = fx * nx + fy * ny + fz * nz
    damped = f_n - params.damping_n_s_per_m * v_n
    if damped < 0.0:
        damped = 0.0
    dn = damped - f_n
    fx += dn * nx
    fy += dn * ny
    fz += dn * nz
    if params.viscous_n_s_per_m > 0.0:
        bv = params.viscous_n_s_per_m
        fx -= bv * (vx - v_n * nx)
        fy -= bv * (vy - v_n * ny)
        fz -= bv * (vz - v_n * nz)
    return (fx, fy, fz), Proxy(qx, qy, qz, True, sticking, depth)
