"""The benchmark's scenes: one camera model, its variants, the lights, a tuned and a held-out set.

Every scene is :func:`depth.synthetic.lightfield.synthesize_lightfield` through
:class:`depth.synthetic.camera.CameraModel`.  Two sets:

* ``tuned`` - seeds 1, 2, 3 and the default camera / light parameters: every parameter the
  pipeline has was chosen on these;
* ``held_out`` - seeds 101, 102, 103, another skin (deeper, denser furrows, shallower wrinkles),
  another camera (1.3° between views at 28 µm pixels, stronger vignetting, more exposure
  jitter and noise) and other lights (another azimuth, a lower grazing light, a flash closer
  to the lens, a stronger falloff).  Nothing was tuned on them; reports show both.

Camera cases (diffuse light): ``equal`` (ideal: equally bright views), ``gain`` (each view a
constant gain, corner views 25 % darker), ``vignetted`` (the lenslet camera's falloff that moves
with the view, corner views about half as bright, ±5 % exposure per view), ``devignetted`` (the
same divided by an imperfect white image: residue and amplified noise), ``lenslet`` (rendered
through the raw hexagonal lenslet synthesiser and decoded: demosaicing, resampling).
An oracle case, not in the default list: ``vignetted_true_gains`` - the ``vignetted`` views
divided by their *true* gain fields (the camera's vignetting, exposure and white balance,
recomputed from the scene's seed), as a perfect flat-field would leave them: what remains of the
``vignetted`` case's excess over ``equal`` is the noise, amplified where the views were dark.
Lights (camera ``vignetted``): ``diffuse``, ``grazing`` (cast shadows), ``flash`` (saturating
sheen that moves between views), ``falloff`` (diffuse light of a near source, darker across).

Metrics (:func:`scene_metrics`): MSE×100, BadPix(0.07), BadPix(0.03) (HCI, 15 px border), the
height error in µm (RMS after removing the mean offset, which a relative heightfield does
not define), and the wrinkle correlation of issue 10 (high-pass above a 4 px Gaussian).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from depth.estimation.metrics import disparity_metrics, wrinkle_depth_recovery, wrinkle_fidelity
from depth.lightfield.model import LightField
from depth.synthetic.camera import CameraModel, draw_view
from depth.synthetic.lightfield import SynthConfig, camera_rng, synthesize_lightfield
from depth.synthetic.skin_model import SkinParameters

__all__ = ["SETS", "CAMERA_CASES", "ORACLE_CASES", "LIGHT_CASES", "scene_config", "make_scene", "scene_metrics",
           "true_view_gains"]

SETS = {"tuned": (1, 2, 3), "held_out": (101, 102, 103)}
CAMERA_CASES = ("equal", "gain", "vignetted", "devignetted", "lenslet")
#: Cases that hand the pipeline something it would have to estimate: bounds, not benchmarks.
ORACLE_CASES = ("vignetted_true_gains",)
LIGHT_CASES = ("diffuse", "grazing", "flash", "falloff")
#: Subsurface blur of the albedo in every scene (m): skin is translucent.
SUBSURFACE_BLUR_M = {"tuned": 15e-6, "held_out": 20e-6}


def _camera(which: str, case: str) -> CameraModel:
    base = CameraModel() if which == "tuned" else CameraModel(
        spacing_m=28e-6, view_angle_step_deg=1.3, corner_view_gain=0.45, field_falloff=0.3, falloff_shift=0.6,
        noise_gain=5e-4, noise_floor=3.5e-3, devignetting_residue=0.07)
    jitter = 0.05 if which == "tuned" else 0.07
    if case == "equal":
        return replace(base, corner_view_gain=1.0, field_falloff=0.0)
    if case == "gain":
        return replace(base, corner_view_gain=0.75, field_falloff=0.0)
    if case == "vignetted":
        return replace(base, exposure_jitter=jitter)
    if case == "devignetted":
        return replace(base, exposure_jitter=jitter, devignetted=True)
    if case == "lenslet":
        return replace(base, lenslet=True)
    raise ValueError(f"unknown camera case {case!r}; known: {CAMERA_CASES}")


def scene_config(which: str, seed: int, case: str = "equal", light: str = "diffuse", size: int = 128,
                 n_views: int = 9) -> SynthConfig:
    """The :class:`SynthConfig` of one scene: set ``which``, camera ``case``, ``light``."""
    if which not in SETS:
        raise ValueError(f"unknown scene set {which!r}; known: {sorted(SETS)}")
    if light not in LIGHT_CASES:
        raise ValueError(f"unknown light {light!r}; known: {LIGHT_CASES}")
    held = which == "held_out"
    skin = SkinParameters(furrow_depth_m=55e-6, furrow_spacing_m=0.48e-3, wrinkle_depth_m=75e-6) if held \
        else SkinParameters()
    light_kw: dict[str, Any] = {"light": "diffuse" if light == "falloff" else light,
                                "light_falloff": (0.5 if held else 0.4) if light == "falloff" else 0.0}
    if held:
        light_kw.update(light_azimuth_deg=200.0, grazing_elevation_deg=12.0, flash_offset_deg=6.0)
    return SynthConfig(shape=(size, size), n_views=n_views, camera=_camera(which, case), seed=seed, skin=skin,
                       subsurface_blur_m=SUBSURFACE_BLUR_M[which], **light_kw)


def true_view_gains(config: SynthConfig) -> np.ndarray:
    """The gain (U, V, H, W, 3) float64 that :func:`depth.synthetic.camera.apply_camera` gave each
    view of ``config``'s light field (vignetting x exposure x white balance), its random draws
    replayed by :func:`depth.synthetic.camera.draw_view` from the renderer's generator (not for
    lenslet-rendered or devignetted scenes, whose views are divided again after the noise)."""
    cam = config.camera
    if cam.lenslet or cam.devignetted:
        raise ValueError("true_view_gains: a lenslet-rendered or devignetted scene's gains are not the camera's "
                         "before the noise")
    n, shape = config.n_views, tuple(config.shape)
    centre = n // 2
    rng = camera_rng(config.seed)
    gains = np.empty((n, n, *shape, 3), np.float64)
    for u in range(n):
        for v in range(n):
            gains[u, v] = draw_view(cam, n, shape, u - centre, v - centre, rng).gain
    return gains


def make_scene(which: str, seed: int, case: str = "equal", light: str = "diffuse", size: int = 128,
               n_views: int = 9) -> LightField:
    """Render one scene (see :func:`scene_config`; ``case`` may also be one of :data:`ORACLE_CASES`)."""
    if case == "vignetted_true_gains":
        config = scene_config(which, seed, "vignetted", light, size, n_views)
        lf = synthesize_lightfield(config)
        # brought to the equal camera's brightness (its exposure, no vignetting), clipped at full scale
        ratio = true_view_gains(scene_config(which, seed, "equal", light, size, n_views)) / true_view_gains(config)
        views = np.clip(lf.views.astype(np.float64) * ratio, 0.0, 1.0).astype(np.float32)
        return LightField(views=views, metadata=lf.metadata, ground_truth=lf.ground_truth)
    return synthesize_lightfield(scene_config(which, seed, case, light, size, n_views))


def scene_metrics(disparity: np.ndarray, truth: np.ndarray, depth_per_disparity_m: float,
                  border: int = 15) -> dict[str, float]:
    """HCI metrics, height error (µm) and the 4 px wrinkle correlation of one estimate."""
    out = disparity_metrics(disparity, truth, border)
    inner = (slice(border, -border), slice(border, -border))
    err = (np.asarray(disparity, np.float64) - truth)[inner]
    out["height_rms_um"] = float(np.sqrt(np.mean((err - err.mean()) ** 2)) * depth_per_disparity_m * 1e6)
    out["wrinkle_corr_4px"] = wrinkle_fidelity(disparity, truth, border, sigma_px=4.0)
    out["wrinkle_depth_4px"] = wrinkle_depth_recovery(disparity, truth, border, sigma_px=4.0)
    return out
