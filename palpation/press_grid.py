"""Systematic palpation: press on a grid over the patch and map the apparent stiffness.

``palpate --sim --stroke press-grid`` and the tissue benchmark use :func:`press_grid`: the
simulated stylus presses at each point of a ``grid`` x ``grid`` lattice over the central
``cover`` fraction of the patch (each press a closed ``press`` stroke of
:mod:`devices.sim`: hover, descend until the hand's force limit holds, hold, lift off; each on
rested skin, seeded ``seed + k``), and the map records, at the end of each hold, the
indentation of the skin (mm), the force on the stylus (N) and their ratio, the apparent
(secant) stiffness in N/mm of skin.  Deterministic from ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depth.estimation.heightfield import Heightfield
from devices.base import load_profile
from palpation.params import integer_at_least, positive
from palpation.render import RenderParams
from palpation.scene import DEFAULT_HEIGHT_GAIN, DEFAULT_SCALE, build_surface, place_heightfield
from palpation.servo import ServoLoop, SimulatedClock
from palpation.surface import SurfaceParams
from palpation.tissue import Inclusion, TissueParams
from palpation.trace import TraceRecorder

__all__ = ["StiffnessMap", "press_grid", "save_stiffness_map", "footprint_auc", "PRESS_TIMING"]

#: Timing of each press of the grid (s): shorter than a default press, the hold long enough
#: for the fast Prony arm to settle; the hover outlasts the safety envelope's 0.5 s ramp-in.
PRESS_TIMING = {"hover_s": 0.3, "approach_s": 0.35, "hold_s": 0.5, "lift_s": 0.2}
#: The end of each hold that is averaged (s).
_TAIL_S = 0.05


@dataclass(frozen=True)
class StiffnessMap:
    """What :func:`press_grid` measured; arrays are ``(grid, grid)``, rows along y."""

    x_mm: np.ndarray
    y_mm: np.ndarray
    indentation_mm: np.ndarray
    force_n: np.ndarray
    stiffness_n_per_mm: np.ndarray
    faults: int = 0


def press_grid(hf: Heightfield, tissue: TissueParams | None, grid: int = 7, force_n: float = 1.0, seed: int = 0,
               cover: float = 0.7, profile: str = "sim", render_params: RenderParams | None = None,
               surface_params: SurfaceParams | None = None, scale: float = DEFAULT_SCALE,
               height_gain: float = DEFAULT_HEIGHT_GAIN, progress: bool = False,
               touchable: np.ndarray | None = None, **timing: float) -> StiffnessMap:
    """Press at ``grid`` x ``grid`` points of ``hf`` (see the module docstring).

    ``tissue``: the tissue under the skin (``None``: the rigid wall); ``timing`` overrides
    :data:`PRESS_TIMING`; ``touchable``: :func:`palpation.surface.touchable_heights` of ``hf`` with
    ``surface_params`` when the caller has it (it is not prepared again).
    """
    from palpation.simulate import place_tissue, stroke_device

    integer_at_least("grid", grid, 2)
    positive("force_n", force_n, "N")
    if not 0 < cover <= 1:
        raise ValueError(f"cover must be in (0, 1], got {cover!r}")
    info = load_profile(profile)
    scene = place_heightfield(hf, info, scale=scale, height_gain=height_gain)
    surface = build_surface(hf, scene, surface_params, bandlimited=touchable)
    placed = None if tissue is None else place_tissue(tissue, hf, scene, profile)
    height_m, width_m = hf.extent_m
    xs = np.linspace((1 - cover) / 2, (1 + cover) / 2, grid) * width_m * 1e3
    ys = np.linspace((1 - cover) / 2, (1 + cover) / 2, grid) * height_m * 1e3
    shape = (grid, grid)
    indentation, force = np.zeros(shape), np.zeros(shape)
    faults = 0
    times = {**PRESS_TIMING, **timing}
    points = [(j, i) for j in range(grid) for i in range(grid)]
    if progress:
        from tqdm import tqdm

        points = tqdm(points, desc="press-grid", unit="press")
    z_scale = scene.z_scale
    for k, (j, i) in enumerate(points):
        device = stroke_device(surface, scene, hf, "press", force_n=force_n, seed=seed + k, profile=profile,
                               at_mm=(float(xs[i]), float(ys[j])), tissue=tissue, **times)
        recorder = TraceRecorder(capacity=int(device.schedule.duration_s / info.period_s) + 16)
        with device:
            loop = ServoLoop(device, surface, render_params, scene=scene, recorder=recorder, tissue=placed)
            result = loop.run(SimulatedClock(info.period_s))
        faults += bool(result.fault)
        trace = recorder.trace()
        t = trace["t_s"]
        end = device.schedule.work_end_s
        tail = (t >= end - _TAIL_S) & (t < end) & (trace["contact"] > 0)
        if not np.any(tail):
            indentation[j, i] = force[j, i] = math.nan
            continue
        # Skin indentation: the proxy rests on the undeformed surface above the stylus.
        depth = (trace["proxy_z_m"] - trace["device_z_m"])[tail] * 1e3
        if tissue is None:  # the rigid wall's proxy is the spring's end; its indentation is force / K
            k_n_per_m = (render_params or RenderParams()).stiffness_n_per_m
            depth = trace["render_force_z_n"][tail] / k_n_per_m / z_scale * 1e3
        indentation[j, i] = float(np.mean(depth))
        force[j, i] = float(np.mean(trace["force_z_n"][tail]))
    with np.errstate(divide="ignore", invalid="ignore"):
        stiffness = force / indentation
    return StiffnessMap(xs, ys, indentation, force, stiffness, faults)


def save_stiffness_map(smap: StiffnessMap, out_dir: str | Path, inclusions: tuple[Inclusion, ...] = (),
                       title: str = "apparent stiffness") -> tuple[Path, Path]:
    """Write ``stiffness_map.npz`` and ``stiffness_map.png`` into ``out_dir`` (atomically);
    ``inclusions`` are outlined on the picture."""
    from depth.fileio import atomic_save_bytes, save_figure_png

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    import io

    buf = io.BytesIO()
    np.savez(buf, x_mm=smap.x_mm, y_mm=smap.y_mm, indentation_mm=smap.indentation_mm, force_n=smap.force_n,
             stiffness_n_per_mm=smap.stiffness_n_per_mm)
    npz = out / "stiffness_map.npz"
    atomic_save_bytes(npz, buf.getvalue())
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    dx = (smap.x_mm[1] - smap.x_mm[0]) / 2
    dy = (smap.y_mm[1] - smap.y_mm[0]) / 2
    im = ax.imshow(smap.stiffness_n_per_mm, origin="lower", cmap="magma",
                   extent=(smap.x_mm[0] - dx, smap.x_mm[-1] + dx, smap.y_mm[0] - dy, smap.y_mm[-1] + dy))
    for inc in inclusions:
        ax.add_patch(plt.Circle((inc.x_mm, inc.y_mm), inc.radius_mm, fill=False, color="cyan", lw=1.2))
    fig.colorbar(im, ax=ax, label="apparent stiffness (N/mm of skin)")
    ax.set_xlabel("x (mm, skin)")
    ax.set_ylabel("y (mm, skin)")
    ax.set_title(title)
    png = out / "stiffness_map.png"
    save_figure_png(fig, png)
    plt.close(fig)
    return npz, png


def footprint_auc(smap: StiffnessMap, inclusion: Inclusion) -> float:
    """Area under the ROC curve of the stiffness map as a detector of the inclusion's footprint
    (grid points within ``radius_mm`` of its centre, laterally): the probability that a point
    inside is stiffer than a point outside (ties count half; Mann--Whitney)."""
    xx, yy = np.meshgrid(smap.x_mm, smap.y_mm)
    inside = np.hypot(xx - inclusion.x_mm, yy - inclusion.y_mm) <= inclusion.radius_mm
    values = smap.stiffness_n_per_mm
    pos, neg = values[inside & np.isfinite(values)], values[~inside & np.isfinite(values)]
    if pos.size == 0 or neg.size == 0:
        raise ValueError("footprint_auc: the grid has no point inside (or none outside) the inclusion's footprint")
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return float((greater + 0.5 * ties) / (pos.size * neg.size))
