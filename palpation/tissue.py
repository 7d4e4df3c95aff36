"""Soft-tissue law under the surface: nonlinear indentation, creep and relaxation, inclusions.

The law is one pure function, :func:`tissue_response`: (tissue, device point, vertical
indentation, viscoelastic state) -> (normal force, lateral force of the buried structure,
new state, stored energy).  :func:`palpation.render.render_contact` calls it when it is given
a :class:`Tissue` and puts the friction cone on top; without one the contact is today's rigid
wall, bit for bit.  Parameters live in :class:`TissueParams` (skin frame, millimetres and
kilopascals as in the tissue file); :func:`build_tissue` maps them to the device frame once,
into tables, so that a tick only interpolates.

Model (skin frame, SI; ``delta`` the vertical indentation of the skin, metres)
-------------------------------------------------------------------------------
1. **Layered Hertz contact.**  A sphere of radius ``R`` (``probe_radius_mm``) pressed ``delta``
   into a layered slab (epidermis, dermis, subcutis, bonded to a rigid base at depth ``H``):

       F_e(delta) = (16/9) sqrt(R) delta^(3/2) E_eff(delta) exp(beta delta / H_c)

   ``16/9 = (4/3) / (1 - nu^2)`` with ``nu = 0.5`` (Hertz).  ``E_eff`` is the slab's modulus
   seen through the contact: each depth slice is a set of parallel columns (Voigt: the
   inclusions' area fraction ``f(z)`` of the loaded disk at that depth raises the slice's
   modulus to ``(1 - f) E(z) + f E_incl``), the slices are in series (Reuss), weighted by the
   Boussinesq axial stress under a disk of the contact radius ``a = sqrt(R delta)``,

       1 / E_eff = (1 / (c0 a)) integral_0^H s(z / a) / E_slice(z) dz,
       s(t) = 1 - t^3 / (1 + t^2)^(3/2),   c0 = integral_0^inf s(t) dt = 2,

   so that a homogeneous half-space gives Hertz exactly, a finite slab stiffens as the contact
   widens, and a stiff inclusion under the probe stiffens the answer more the deeper the press
   reaches it (its depth, size and the indentation all enter through ``s`` and ``f``).  The
   exponential is the J-curve of the compliant tissue (collagen recruitment, fat compaction):
   ``H_c = E_min integral_0^H dz / E_slice(z)`` is the column's thickness counted in its
   softest layer, so a stiff inclusion also shortens the compliant column.  ``beta``:
   ``jcurve_beta``.  On loading this is a Hunt--Crossley spring ``k delta^n`` whose exponent
   grows from 1.5 (Hertz) as the press deepens.
2. **Viscoelasticity** (generalised Maxwell / Prony series, passive by construction).  With the
   instantaneous law ``F_e`` and Prony fractions ``g_i`` (``g_inf = 1 - sum g_i``), each arm
   ``i`` has an internal state ``q_i`` (a viscous indentation) relaxing towards ``delta``,
   ``q_i <- delta + (q_i - delta) exp(-T / tau_i)``, and

       F = g_inf F_e(delta) + sum_i g_i F_e(delta - q_i)      (F_e(w) = 0 for w <= 0).

   A held indentation relaxes to ``g_inf F_e``; a held force creeps until ``g_inf F_e(delta)``
   carries it.  The stored energy ``S = g_inf W(delta) + sum g_i W(delta - q_i)``, ``W`` the
   integral of ``F_e``, never grows by the ``q`` update (each ``q_i`` moves towards ``delta``
   and ``W`` is monotone), so the arms only dissipate.  The arms go slack (``F_e = 0``) when
   ``q_i > delta``: skin that was pressed recovers over ``tau_i`` and never pulls the stylus.
3. **Device frame and slope clamp.**  Indentation in the device frame is ``e = z_scale delta``
   (the scene's height magnification); forces are the same newtons.  The law is tabulated on
   ``e`` at every node of a lateral grid (one node when there are no inclusions) and the
   table is re-integrated with its slope clamped: ``dF_e/de <= k_max = min(device maximum
   stiffness, 2 (b - B_max) / T)`` (Colgate & Schenkel's bound ``b > K T / 2 + B`` with the
   law's largest damping ``B_max``), so the sum of the arms' slopes never exceeds ``k_max``
   either.  Between nodes the tables are blended bilinearly (non-negative weights: the slope
   bound holds everywhere) and the lateral force is ``-grad_xy S``, which keeps the field
   conservative where the buried structure changes under a sliding stylus.
4. **Damping and texture.**  Hunt--Crossley damping ``B = lambda_hc F`` (capped at ``B_max``) acts
   on the normal velocity in the contact model; the texture's lateral gain
   ``exp(-delta / texture_fade)`` falls as the skin is pressed (furrows flatten).

Parameter sources are given in :class:`TissueParams` and ``assets/docs/tissue.md``.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from devices.base import DeviceInfo
from palpation.params import fraction, non_negative, positive

__all__ = ["Layer", "Inclusion", "TissueParams", "Tissue", "TissueFileError", "build_tissue", "load_tissue",
           "tissue_from_option",
           "parse_tissue", "tissue_response", "relax_state", "force_at_indentation", "indentation_at_force",
           "MAX_TISSUE_FILE_BYTES", "LAYER_NAMES"]

#: Largest tissue file read (checked before parsing).
MAX_TISSUE_FILE_BYTES = 256 * 1024
#: The layers of a tissue file, outermost first.
LAYER_NAMES = ("epidermis", "dermis", "subcutis")
_C0 = 2.0  # integral_0^inf (1 - t^3 / (1 + t^2)^(3/2)) dt


class TissueFileError(ValueError):
    """A tissue file that cannot be used (one line naming the file and the field)."""


@dataclass(frozen=True)
class Layer:
    """One layer of the slab: ``thickness_mm`` (skin millimetres) and Young's ``modulus_kpa``."""

    thickness_mm: float
    modulus_kpa: float

    def __post_init__(self) -> None:
        positive("Layer.thickness_mm", self.thickness_mm, "mm")
        positive("Layer.modulus_kpa", self.modulus_kpa, "kPa")


@dataclass(frozen=True)
class Inclusion:
    """A spherical inclusion in the heightfield's frame (skin millimetres from the centre of
    the first cell, before the scene's scale and height gain).

    ``depth_mm``: depth of its centre below the surface (at least ``radius_mm``: it lies under
    the skin); ``stiffness_ratio``: its modulus over that of the layer its centre lies in.
    """

    x_mm: float
    y_mm: float
    depth_mm: float = 1.5
    radius_mm: float = 1.5
    stiffness_ratio: float = 5.0

    def __post_init__(self) -> None:
        for name in ("x_mm", "y_mm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)):
                raise ValueError(f"Inclusion.{name} must be a finite number, got {value!r}")
        positive("Inclusion.radius_mm", self.radius_mm, "mm")
        positive("Inclusion.depth_mm", self.depth_mm, "mm")
        positive("Inclusion.stiffness_ratio", self.stiffness_ratio)
        if self.depth_mm < self.radius_mm:
            raise ValueError(f"Inclusion.depth_mm must be at least radius_mm ({self.radius_mm!r} mm: it lies under "
                             f"the surface), got {self.depth_mm!r} mm")


#: Default layers: thickness (mm) and modulus (kPa).  Epidermis 0.1 mm at 1 MPa (Geerligs et al.
#: 2011: 1-2 MPa by micro-indentation); dermis 1.2 mm at 40 kPa and subcutis 3 mm at 15 kPa,
#: chosen inside the published in-vivo spread (see assets/docs/tissue.md) so that the slab
#: answers a 1 N press of the 1.5 mm probe with about 3 mm of indentation.
DEFAULT_LAYERS = (Layer(0.1, 1000.0), Layer(1.2, 40.0), Layer(3.0, 15.0))
#: Default Prony series (fraction, time constant s): a fast and a slow exponential, as the
#: in-vivo transient response of skin to a pressure step (time constants of order 10 ms and
#: 0.1-1 s); fractions leave g_inf = 0.45, inside the residual ratio 0.28-0.47 of QLV fits
#: (Wang et al. 2015).
DEFAULT_PRONY = ((0.25, 0.01), (0.30, 0.5))


@dataclass(frozen=True)
class TissueParams:
    """Parameters of the tissue law (skin frame; see the module docstring).

    Parameters
    ----------
    layers : 3 Layers
        Epidermis, dermis, subcutis (defaults :data:`DEFAULT_LAYERS`).
    inclusions : tuple of Inclusion
        Default none.
    probe_radius_mm : float
        Radius of the pressing tip, skin mm (default 1.5: a stylus ball; a fingertip is 5-8).
    jcurve_beta : float
        J-curve exponent ``beta`` (default 1.0).
    prony : tuple of (fraction, tau_s)
        Prony series (default :data:`DEFAULT_PRONY`); fractions sum to less than 1.
    hunt_crossley_s_per_m : float
        Hunt--Crossley damping ``lambda_hc``: damping ``B = lambda_hc F`` (device frame, s/m;
        default 0.3: 0.3 N s/m at 1 N, today's wall damping).
    max_damping_n_s_per_m : float
        Cap on that damping (default 0.5; also at most half the device's physical damping).
    texture_fade_mm : float
        Skin indentation over which the texture's lateral gain falls by ``1/e`` (default
        1.5 mm: a light touch of ~1 mm keeps half the texture, a 1 N press of ~4 mm a tenth;
        0 keeps the texture at full gain).
    """

    layers: tuple[Layer, ...] = DEFAULT_LAYERS
    inclusions: tuple[Inclusion, ...] = ()
    probe_radius_mm: float = 1.5
    jcurve_beta: float = 1.0
    prony: tuple[tuple[float, float], ...] = DEFAULT_PRONY
    hunt_crossley_s_per_m: float = 0.3
    max_damping_n_s_per_m: float = 0.5
    texture_fade_mm: float = 1.5

    def __post_init__(self) -> None:
        if len(self.layers) != len(LAYER_NAMES) or not all(isinstance(x, Layer) for x in self.layers):
            raise ValueError(f"TissueParams.layers must be {len(LAYER_NAMES)} Layers ({', '.join(LAYER_NAMES)})")
        if not all(isinstance(x, Inclusion) for x in self.inclusions):
            raise ValueError("TissueParams.inclusions must be Inclusions")
        positive("TissueParams.probe_radius_mm", self.probe_radius_mm, "mm")
        non_negative("TissueParams.jcurve_beta", self.jcurve_beta)
        non_negative("TissueParams.hunt_crossley_s_per_m", self.hunt_crossley_s_per_m, "s/m")
        non_negative("TissueParams.max_damping_n_s_per_m", self.max_damping_n_s_per_m, "N s/m")
        non_negative("TissueParams.texture_fade_mm", self.texture_fade_mm, "mm")
        total = 0.0
        for k, term in enumerate(self.prony):
            if len(term) != 2:
                raise ValueError(f"TissueParams.prony[{k}] must be (fraction, tau_s), got {term!r}")
            total += fraction(f"TissueParams.prony[{k}].fraction", term[0])
            positive(f"TissueParams.prony[{k}].tau_s", term[1], "s")
        if total >= 1.0:
            raise ValueError(f"TissueParams.prony fractions must sum to less than 1, got {total:g}")
        depth = self.thickness_mm
        for k, inc in enumerate(self.inclusions):
            if inc.depth_mm + inc.radius_mm > depth:
                raise ValueError(f"TissueParams.inclusions[{k}] reaches {inc.depth_mm + inc.radius_mm:g} mm, below "
                                 f"the {depth:g} mm slab")

    @property
    def thickness_mm(self) -> float:
        """Total slab thickness ``H``, mm."""
        return float(sum(layer.thickness_mm for layer in self.layers))

    @property
    def g_inf(self) -> float:
        """Equilibrium fraction ``1 - sum g_i``."""
        return 1.0 - sum(g for g, _ in self.prony)


# --------------------------------------------------------------------------------------------
# The tissue file (JSON)
# --------------------------------------------------------------------------------------------

_TOP_KEYS = {"layers", "inclusions", "probe_radius_mm", "jcurve_beta", "prony", "hunt_crossley_s_per_m",
             "max_damping_n_s_per_m", "texture_fade_mm", "about"}
_INCLUSION_KEYS = ("x_mm", "y_mm", "depth_mm", "radius_mm", "stiffness_ratio")


def _number(where: str, field_name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise TissueFileError(f"{where}: field {field_name!r} must be a finite number, got {value!r}")
    return float(value)


def parse_tissue(data: object, where: str = "tissue") -> TissueParams:
    """:class:`TissueParams` from a parsed tissue file (absent fields take the defaults).

    Raises :class:`TissueFileError` with one line naming ``where`` and the field.
    """
    if not isinstance(data, dict):
        raise TissueFileError(f"{where}: the file must hold a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise TissueFileError(f"{where}: unknown field {unknown[0]!r} (known: {', '.join(sorted(_TOP_KEYS))})")
    kwargs: dict = {}
    try:
        layers = list(DEFAULT_LAYERS)
        given = data.get("layers", {})
        if not isinstance(given, dict):
            raise TissueFileError(f"{where}: field 'layers' must be an object with {', '.join(LAYER_NAMES)}")
        for name in given:
            if name not in LAYER_NAMES:
                raise TissueFileError(f"{where}: unknown field 'layers.{name}' (known: {', '.join(LAYER_NAMES)})")
        for k, name in enumerate(LAYER_NAMES):
            spec = given.get(name, {})
            if not isinstance(spec, dict):
                raise TissueFileError(f"{where}: field 'layers.{name}' must be an object")
            extra = sorted(set(spec) - {"thickness_mm", "modulus_kpa"})
            if extra:
                raise TissueFileError(f"{where}: unknown field 'layers.{name}.{extra[0]}'")
            values = {}
            for key in ("thickness_mm", "modulus_kpa"):
                f_name = f"layers.{name}.{key}"
                value = _number(where, f_name, spec.get(key, getattr(layers[k], key)))
                if value <= 0:
                    raise TissueFileError(f"{where}: field {f_name!r} must be positive, got {value!r}")
                values[key] = value
            layers[k] = Layer(**values)
        kwargs["layers"] = tuple(layers)
        inclusions = data.get("inclusions", [])
        if not isinstance(inclusions, list):
            raise TissueFileError(f"{where}: field 'inclusions' must be a list")
        parsed = []
        for k, spec in enumerate(inclusions):
            if not isinstance(spec, dict):
                raise TissueFileError(f"{where}: field 'inclusions[{k}]' must be an object")
            extra = sorted(set(spec) - set(_INCLUSION_KEYS))
            if extra:
                raise TissueFileError(f"{where}: unknown field 'inclusions[{k}].{extra[0]}'")
            for key in ("x_mm", "y_mm"):
                if key not in spec:
                    raise TissueFileError(f"{where}: field 'inclusions[{k}].{key}' is required")
            values = {key: _number(where, f"inclusions[{k}].{key}", spec[key]) for key in _INCLUSION_KEYS if key in spec}
            try:
                parsed.append(Inclusion(**values))
            except ValueError as exc:
                raise TissueFileError(f"{where}: field 'inclusions[{k}]': {exc}") from None
        kwargs["inclusions"] = tuple(parsed)
        for key in ("probe_radius_mm", "jcurve_beta", "hunt_crossley_s_per_m", "max_damping_n_s_per_m",
                    "texture_fade_mm"):
            if key in data:
                kwargs[key] = _number(where, key, data[key])
        if "prony" in data:
            terms = data["prony"]
            if not isinstance(terms, list):
                raise TissueFileError(f"{where}: field 'prony' must be a list of {{\"fraction\", \"tau_s\"}}")
            prony = []
            for k, term in enumerate(terms):
                if not isinstance(term, dict) or set(term) != {"fraction", "tau_s"}:
                    raise TissueFileError(f"{where}: field 'prony[{k}]' must be {{\"fraction\": ..., \"tau_s\": ...}}")
                prony.append((_number(where, f"prony[{k}].fraction", term["fraction"]),
                              _number(where, f"prony[{k}].tau_s", term["tau_s"])))
            kwargs["prony"] = tuple(prony)
        return TissueParams(**kwargs)
    except TissueFileError:
        raise
    except ValueError as exc:  # a TissueParams / Layer check: it names the field
        raise TissueFileError(f"{where}: {exc}") from None


def load_tissue(path: str | os.PathLike) -> TissueParams:
    """Read a tissue file (JSON, at most :data:`MAX_TISSUE_FILE_BYTES`, checked before parsing)."""
    from depth.fileio import read_json_limited  # the shared header-first size check

    path = Path(path)
    data = read_json_limited(path, MAX_TISSUE_FILE_BYTES, error=TissueFileError, what="tissue file")
    return parse_tissue(data, where=f"tissue file {path}")


def tissue_from_option(text: str | TissueParams | None) -> TissueParams | None:
    """A ``--tissue`` value: ``'rigid'`` (or ``None``) -> ``None`` (the rigid wall); ``'skin'`` -> the
    default :class:`TissueParams`; anything else is a tissue file (:func:`load_tissue`).  Parameters
    already parsed (a :class:`TissueParams`) are returned as they are."""
    if isinstance(text, TissueParams):
        return text
    if text is None or text == "rigid":
        return None
    if text == "skin":
        return TissueParams()
    return load_tissue(text)


# --------------------------------------------------------------------------------------------
# The layered kernel (precomputed, numpy)
# --------------------------------------------------------------------------------------------

def _lens_area(r1: np.ndarray, r2: np.ndarray, d: float) -> np.ndarray:
    """Overlap area of disks of radii ``r1`` and ``r2`` (arrays) whose centres are ``d`` apart."""
    r1, r2 = np.broadcast_arrays(np.asarray(r1, float), np.asarray(r2, float))
    out = np.zeros(r1.shape)
    inside = (d <= np.abs(r1 - r2)) & (r1 > 0)
    out[inside] = np.pi * np.minimum(r1, r2)[inside] ** 2
    part = ~inside & (d < r1 + r2) & (r1 > 0)
    if np.any(part) and d > 0:
        a, b = r1[part], r2[part]
        ca = np.clip((d * d + a * a - b * b) / (2 * d * a), -1, 1)
        cb = np.clip((d * d + b * b - a * a) / (2 * d * b), -1, 1)
        k = np.clip((-d + a + b) * (d + a - b) * (d - a + b) * (d + a + b), 0, None)
        out[part] = a * a * np.arccos(ca) + b * b * np.arccos(cb) - 0.5 * np.sqrt(k)
    return out


def force_at_indentation(params: TissueParams, delta_m: np.ndarray, x_mm: float = math.nan,
                         y_mm: float = math.nan, slices: int = 160) -> np.ndarray:
    """Instantaneous elastic force ``F_e`` (N) at skin indentations ``delta_m`` (m), at the skin
    point (``x_mm``, ``y_mm``) of the heightfield frame (NaN: away from every inclusion).

    Step 1 of the module docstring, evaluated with ``slices`` depth slices.
    """
    delta = np.atleast_1d(np.asarray(delta_m, dtype=np.float64))
    thick = np.array([layer.thickness_mm for layer in params.layers]) * 1e-3
    modulus = np.array([layer.modulus_kpa for layer in params.layers]) * 1e3
    depth = float(thick.sum())
    dz = depth / slices
    z = (np.arange(slices) + 0.5) * dz
    tops = np.concatenate([[0.0], np.cumsum(thick)[:-1]])
    layer_of = np.clip(np.searchsorted(tops, z, side="right") - 1, 0, len(thick) - 1)
    e_z = modulus[layer_of]
    e_min = float(modulus.min())
    radius = params.probe_radius_mm * 1e-3
    a = np.sqrt(radius * np.maximum(delta, 1e-12))[:, None]  # (n, 1)
    e_slice = np.broadcast_to(e_z, (len(delta), slices)).copy()
    if math.isfinite(x_mm) and math.isfinite(y_mm):
        for inc in params.inclusions:
            s = math.hypot(x_mm - inc.x_mm, y_mm - inc.y_mm) * 1e-3
            r, d = inc.radius_mm * 1e-3, inc.depth_mm * 1e-3
            if s >= r + float(a.max()):
                continue
            e_inc = inc.stiffness_ratio * float(modulus[int(np.clip(np.searchsorted(tops, d, side="right") - 1, 0, 2))])
            rho = np.sqrt(np.clip(r * r - (z - d) ** 2, 0.0, None))[None, :]
            cover = _lens_area(np.broadcast_to(rho, e_slice.shape), np.broadcast_to(a, e_slice.shape), s) / (np.pi * a * a)
            e_slice += np.minimum(cover, 1.0) * (e_inc - e_z[None, :])
    t = z[None, :] / a
    weight = 1.0 - t ** 3 / (1.0 + t * t) ** 1.5
    e_eff = _C0 * a[:, 0] / np.sum(weight / e_slice * dz, axis=1)
    h_c = e_min * np.sum(dz / e_slice, axis=1)
    force = (16.0 / 9.0) * math.sqrt(radius) * delta ** 1.5 * e_eff * np.exp(params.jcurve_beta * delta / h_c)
    return np.where(delta > 0, force, 0.0)


def indentation_at_force(params: TissueParams, force_n: float, x_mm: float = math.nan, y_mm: float = math.nan,
                         equilibrium: bool = False) -> float:
    """Skin indentation (m) at which the instantaneous (or, ``equilibrium``, the relaxed) law
    carries ``force_n`` (bisection; no slope clamp)."""
    target = force_n / (params.g_inf if equilibrium else 1.0)
    lo, hi = 0.0, params.thickness_mm * 1e-3
    if force_at_indentation(params, hi, x_mm, y_mm)[0] < target:
        return hi
    for _ in range(48):
        mid = 0.5 * (lo + hi)
        if force_at_indentation(params, mid, x_mm, y_mm)[0] < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------------------------
# The tissue in the device frame (tables) and the per-tick law
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Tissue:
    """A tissue placed in a device's frame: tables of the clamped law and the constants of a
    tick (built by :func:`build_tissue`; treat as read-only).

    ``force_n[node][j]`` and ``energy_j[node][j]`` are the instantaneous law and its integral at
    indentation ``j * step_m`` (device metres); nodes form an ``nx`` x ``ny`` grid from
    ``(x0_m, y0_m)`` with spacing ``dx_m`` (one node: no lateral variation).
    """

    params: TissueParams
    step_m: float
    inv_step_m: float
    n_steps: int
    force_n: tuple
    energy_j: tuple
    nx: int
    ny: int
    x0_m: float
    y0_m: float
    inv_dx_m: float
    g_inf: float
    fractions: tuple  # Prony fractions g_i
    decays: tuple  # exp(-T / tau_i)
    max_slope_n_per_m: float
    max_damping_n_s_per_m: float
    hunt_crossley_s_per_m: float
    inv_fade_m: float
    z_scale: float
    period_s: float
    rest: tuple = field(default=())
    plain_cell: tuple = (True,)  # per grid cell: all four corners carry the plain law
    plain_node: int = 0  # a node that carries the plain law

    @property
    def lateral(self) -> bool:
        """Whether the law varies over the patch (there are inclusions)."""
        return self.nx > 1


def _clamped_tables(force: np.ndarray, step_m: float, max_slope: float) -> tuple[list, list]:
    slope = np.minimum(np.diff(force) / step_m, max_slope)
    f = np.concatenate([[0.0], np.cumsum(slope * step_m)])
    u = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * step_m)])
    return f.tolist(), u.tolist()


@functools.lru_cache(maxsize=8192)
def _node_force(params: TissueParams, delta_top_m: float, n_steps: int, slices: int, x_mm: float,
                y_mm: float) -> np.ndarray:
    """The law at one grid node, indentations ``linspace(0, delta_top_m, n_steps)`` (N, read-only).

    It does not depend on the height gain (``z_scale`` enters only the clamping of
    :func:`_clamped_tables`), so a live session that changes the gain re-tabulates from here
    in milliseconds instead of re-integrating the kernel at every node (about 0.3 s with inclusions).
    """
    force = force_at_indentation(params, np.linspace(0.0, delta_top_m, n_steps), x_mm, y_mm, slices=slices)
    force.setflags(write=False)
    return force


def build_tissue(params: TissueParams, z_scale: float, info: DeviceInfo, period_s: float | None = None,
                 origin_m: tuple[float, float] = (0.0, 0.0), scale: float = 1.0,
                 extent_m: tuple[float, float] | None = None, n_steps: int = 96,
                 max_nodes: int = 48, slices: int = 96) -> Tissue:
    """Tabulate ``params`` in the device frame of a scene (see the module docstring, step 3).

    Parameters
    ----------
    z_scale : float
        Device metres per skin metre of height (``Scene.z_scale``).
    info : DeviceInfo
        The device profile: its maximum stiffness, physical damping and period bound the law.
    origin_m, scale : the scene's lateral map ``x_dev = origin + scale * x_hf`` (inclusions).
    extent_m : (height, width) of the heightfield patch, skin metres (needed with inclusions).
    n_steps, max_nodes, slices : table resolution (indentation steps; nodes per side of the
        grid; depth slices of the kernel).
    """
    period = float(period_s or info.period_s)
    z_scale = positive("z_scale", z_scale)
    b_phys = info.physical_damping_n_s_per_m
    max_damping = min(params.max_damping_n_s_per_m, info.damping_n_s_per_m, 0.5 * b_phys)
    max_slope = min(info.max_stiffness_n_per_m, 2.0 * (b_phys - max_damping) / period)
    # Tabulate up to the indentation where the instantaneous law reaches twice the device force.
    delta_top = min(indentation_at_force(params, 2.0 * info.max_force_n), params.thickness_mm * 1e-3)
    delta = np.linspace(0.0, delta_top, n_steps)
    step_m = float(delta[1] * z_scale)
    if params.inclusions:
        if extent_m is None:
            raise ValueError("build_tissue: extent_m (the patch size) is needed with inclusions")
        height_m, width_m = extent_m
        spacing = max(max(height_m, width_m) / (max_nodes - 1), 1e-5)
        nx = int(math.floor(width_m / spacing)) + 1
        ny = int(math.floor(height_m / spacing)) + 1
        base = force_at_indentation(params, delta, slices=slices)
        base_tables = _clamped_tables(base, step_m, max_slope)
        reach = math.sqrt(params.probe_radius_mm * 1e-3 * delta_top)
        forces, energies, plain = [], [], []
        for j in range(ny):
            for i in range(nx):
                x_mm, y_mm = i * spacing * 1e3, j * spacing * 1e3
                near = any(math.hypot(x_mm - c.x_mm, y_mm - c.y_mm) * 1e-3 < c.radius_mm * 1e-3 + reach
                           for c in params.inclusions)
                f, u = _clamped_tables(_node_force(params, delta_top, n_steps, slices, x_mm, y_mm), step_m,
                                       max_slope) if near else base_tables
                forces.append(tuple(f))
                energies.append(tuple(u))
                plain.append(not near)
        plain_cell = tuple(plain[j * nx + i] and plain[j * nx + i + 1] and plain[(j + 1) * nx + i]
                           and plain[(j + 1) * nx + i + 1] for j in range(ny - 1) for i in range(nx - 1))
        plain_node = plain.index(True) if True in plain else -1
        if plain_node < 0:
            forces.append(tuple(base_tables[0]))
            energies.append(tuple(base_tables[1]))
            plain_node = len(forces) - 1
        x0, y0, inv_dx = origin_m[0], origin_m[1], 1.0 / (spacing * scale)
    else:
        f, u = _clamped_tables(force_at_indentation(params, delta, slices=slices), step_m, max_slope)
        forces, energies = [tuple(f)], [tuple(u)]
        plain_cell, plain_node = (True,), 0
        nx = ny = 1
        x0 = y0 = 0.0
        inv_dx = 0.0
    decays = tuple(math.exp(-period / tau) for _, tau in params.prony)
    fade = params.texture_fade_mm * 1e-3 * z_scale
    return Tissue(params=params, step_m=step_m, inv_step_m=1.0 / step_m, n_steps=n_steps, force_n=tuple(forces),
                  energy_j=tuple(energies), nx=nx, ny=ny, x0_m=float(x0), y0_m=float(y0), inv_dx_m=inv_dx,
                  g_inf=params.g_inf, fractions=tuple(g for g, _ in params.prony), decays=decays,
                  max_slope_n_per_m=float(max_slope),
                  max_damping_n_s_per_m=float(max_damping), hunt_crossley_s_per_m=params.hunt_crossley_s_per_m,
                  inv_fade_m=(1.0 / fade) if fade > 0 else 0.0, z_scale=z_scale, period_s=period,
                  rest=tuple(0.0 for _ in decays), plain_cell=plain_cell, plain_node=plain_node)


def relax_state(tissue: Tissue, state: tuple, e_m: float) -> tuple:
    """The Prony states after one period at indentation ``e_m`` (device m; 0 out of contact)."""
    if not state:
        return tissue.rest
    return tuple([e_m + (q - e_m) * decay for q, decay in zip(state, tissue.decays)])


def tissue_response(tissue: Tissue, x_m: float, y_m: float, e_m: float, state: tuple
                    ) -> tuple[float, float, float, tuple, float]:
    """One tick of the tissue law (device frame; see the module docstring).

    Parameters
    ----------
    tissue : Tissue
    x_m, y_m : float
        Device point, metres.
    e_m : float
        Vertical indentation of the surface, device metres (> 0 in contact).
    state : tuple
        Prony states ``q_i`` (device metres) from the previous tick (``()`` at start).

    Returns
    -------
    force_n : float
        Vertical force of the tissue (>= 0), N.
    fx_n, fy_n : float
        Lateral force ``-grad_xy S`` of the buried structure (0 without inclusions), N.
    state : tuple
        New Prony states.
    stored_j : float
        Energy ``S`` the tissue holds (elastic and viscoelastic elements), J.
    """
    q = tuple([e_m + (qi - e_m) * decay for qi, decay in zip(state, tissue.decays)]) if state else tissue.rest
    inv, step, last = tissue.inv_step_m, tissue.step_m, tissue.n_steps - 2
    cell = -1
    if tissue.nx > 1:
        u = (x_m - tissue.x0_m) * tissue.inv_dx_m
        v = (y_m - tissue.y0_m) * tissue.inv_dx_m
        nx = tissue.nx
        u = 0.0 if u < 0.0 else (nx - 1.000001 if u > nx - 1.000001 else u)
        v = 0.0 if v < 0.0 else (tissue.ny - 1.000001 if v > tissue.ny - 1.000001 else v)
        i, j = int(u), int(v)
        if not tissue.plain_cell[j * (nx - 1) + i]:
            cell = j * nx + i
    if cell < 0:  # the plain law (no inclusion near): one table
        ft, ut = tissue.force_n[tissue.plain_node], tissue.energy_j[tissue.plain_node]
        m = int(e_m * inv)
        if m > last:
            m = last
        f0 = ft[m]
        d = (ft[m + 1] - f0) * inv * (e_m - m * step)
        g = tissue.g_inf
        f = g * (f0 + d)
        s = g * (ut[m] + (f0 + 0.5 * d) * (e_m - m * step))
        for g, qi in zip(tissue.fractions, q):
            w = e_m - qi
            if w <= 0.0:  # a slack arm
                continue
            m = int(w * inv)
            if m > last:
                m = last
            f0 = ft[m]
            r = w - m * step
            d = (ft[m + 1] - f0) * inv * r
            f += g * (f0 + d)
            s += g * (ut[m] + (f0 + 0.5 * d) * r)
        return f, 0.0, 0.0, q, s
    tx, ty = u - i, v - j
    fts, uts = tissue.force_n, tissue.energy_j
    fa, fb, fc, fd = fts[cell], fts[cell + 1], fts[cell + nx], fts[cell + nx + 1]
    ua, ub, uc, ud = uts[cell], uts[cell + 1], uts[cell + nx], uts[cell + nx + 1]
    f00 = f10 = f01 = f11 = s00 = s10 = s01 = s11 = 0.0
    g, w = tissue.g_inf, e_m
    for k in range(len(q) + 1):
        if k:
            g, w = tissue.fractions[k - 1], e_m - q[k - 1]
            if w <= 0.0:  # a slack arm
                continue
        m = int(w * inv)
        if m > last:
            m = last
        r = w - m * step
        gr = g * r
        # corner (i, j)
        f0 = fa[m]
        d = (fa[m + 1] - f0) * inv * r
        f00 += g * (f0 + d)
        s00 += g * ua[m] + gr * (f0 + 0.5 * d)
        f0 = fb[m]
        d = (fb[m + 1] - f0) * inv * r
        f10 += g * (f0 + d)
        s10 += g * ub[m] + gr * (f0 + 0.5 * d)
        f0 = fc[m]
        d = (fc[m + 1] - f0) * inv * r
        f01 += g * (f0 + d)
        s01 += g * uc[m] + gr * (f0 + 0.5 * d)
        f0 = fd[m]
        d = (fd[m + 1] - f0) * inv * r
        f11 += g * (f0 + d)
        s11 += g * ud[m] + gr * (f0 + 0.5 * d)
    w00, w10, w01, w11 = (1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty
    f = w00 * f00 + w10 * f10 + w01 * f01 + w11 * f11
    s = w00 * s00 + w10 * s10 + w01 * s01 + w11 * s11
    inv_dx = tissue.inv_dx_m
    fx = -((1 - ty) * (s10 - s00) + ty * (s11 - s01)) * inv_dx
    fy = -((1 - tx) * (s01 - s00) + tx * (s11 - s10)) * inv_dx
    return f, fx, fy, q, s
