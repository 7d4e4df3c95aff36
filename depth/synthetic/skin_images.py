"""Training and evaluation pairs for the illumination step (Sec. 3.1 and 4.1 of Ko et al. 2018).

The paper trains its CGAN on 250 microscope images of real skin taken under directional light,
each paired with a reference taken "in an environment where there is little influence of
lighting".  Those images are not public, so this module renders the pairs from the procedural
skin of :mod:`depth.synthetic.skin_model` (one skin model for the whole project), and
:func:`load_pair_folder` reads real pairs when a user has them.

Two renderer variants (:data:`VARIANTS`), so that the network is scored on images made by a
renderer it never saw (issue 11):

* ``"train"`` - **domain-randomised**: the light's kind (directional; grazing, 4-12 deg, with
  long cast shadows; a flash near the lens, 76-88 deg, whose sebum sheen saturates the sensor),
  direction, colour, intensity and falloff; camera blur (Gaussian, sigma 0.3-1.5 px),
  vignetting and Poisson-Gaussian noise; magnification (20-65 um/px, which spans the light
  field's 30 um/px); the encoding (half the inputs sRGB-like gamma ``x^(1/2.2)``, half *linear*
  as the light-field views the depth pipeline feeds the generator); skin tone from pale to dark.
* ``"heldout"`` - used only for evaluation (Table 1's test pairs, and shareable with the depth
  benchmark): a *second* light (fill light from another side, 15-50 % of the key), a defocus
  *disk* instead of a Gaussian blur, spatially *correlated* (demosaicing-like) noise, another
  tone curve (the sRGB piecewise curve, or linear), magnification 25-80 um/px, skin tones and
  reliefs partly outside the training ranges.

The image model (all in linear light until the camera's tone curve):

**Input (light-sensitive, Lytro-grade view)**: Lambertian shading ``max(n . L, 0)`` of the skin's
normals, cast shadows (horizon test marched towards the light, softened over 2 um), the falloff
``1 / (1 + |x - x0|^2 / R^2)`` of a near light, Blinn-Phong sebum highlights
``k_s * oiliness * (n . H)^m`` (camera at zenith), a weak ambient term; then the camera: optics
blur, then the light fields' own camera model (:func:`depth.synthetic.camera.apply_camera` for a
random sub-aperture view of a 9x9 light field: its vignetting, exposure, Poisson-Gaussian noise,
saturation, 8-bit quantisation; devignetted views in half the held-out images), then the tone
curve (or none: linear, as the pipeline's views) and 8 bits.

**Target (illumination-insensitive, texture-enhanced reference)**, the same in both variants: the
skin under uniform frontal light, shading ``0.75 + 0.25 n_z``; creases darkened by their cavity
depth ``c = max(0, G_sigma * h - h)``, ``exp(-k c / 45 um)``; auto-exposed to a mean of 0.42;
the reference optics (Gaussian, 1 px), the sRGB-like tone curve, then an unsharp mask (amount
0.6, sigma 2 px).  The target is always gamma-encoded, whatever the input's encoding.

Lighting conditions are split as in the paper's Table 1: *dim* / *bright* (intensity below /
above 0.8) x *low* / *high* elevation (below / above 35 deg); every seed's condition is
``seed % 4`` so that every split is balanced.  Seeds of the splits are disjoint
(:data:`SPLIT_SEEDS`); the test range is used only by the evaluation.

:func:`make_pair` can also render a *neighbour view* of the same scene (``with_neighbour``): the
radiance warped by the disparity of a random parallax (HCI convention, as
:mod:`depth.synthetic.lightfield`) with its own sensor noise, and the flow field (px) that maps
it back - the light-field view pairs of the generator's warp-consistency loss.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import ndimage

from depth.lightfield.image_io import IMAGE_SUFFIXES, read_rgb_image
from depth.synthetic.camera import CameraModel
from depth.synthetic.skin_model import SKIN_MODEL_VERSION, SkinParameters, SkinPatch, generate_skin

__all__ = [
    "SKIN_IMAGES_VERSION", "SPLIT_SEEDS", "CONDITIONS", "VARIANTS", "LIGHT_KINDS", "Lighting", "SkinPair",
    "PairFolderError", "sample_lighting", "scene_radiance", "camera_model", "camera", "skin_for_seed", "render_input",
    "render_target", "render_lightfield", "make_pair", "make_pairs", "load_pair_folder", "split_seeds", "stack_pairs",
    "stack_neighbours", "describe_generator",
]

#: Version of the image model; recorded in every model card.
SKIN_IMAGES_VERSION = "3"

#: split -> (first seed, last seed + 1); disjoint ranges.
SPLIT_SEEDS: dict[str, tuple[int, int]] = {
    "train": (0, 1_000_000),
    "val": (1_000_000, 1_100_000),
    "test": (2_000_000, 2_100_000),
}

#: condition index (seed % 4) -> (brightness, elevation) labels.
CONDITIONS: tuple[tuple[str, str], ...] = (("dim", "low"), ("dim", "high"), ("bright", "low"), ("bright", "high"))

#: Renderer variants: the domain-randomised training renderer and the held-out one.
VARIANTS = ("train", "heldout")
#: Kinds of key light.
LIGHT_KINDS = ("directional", "grazing", "flash")

_DIM_BRIGHT_SPLIT = 0.8
_LOW_HIGH_SPLIT_DEG = 35.0
_GAMMA = 1.0 / 2.2
_VIEWS = 9  # the light field's views per axis (depth.synthetic.lightfield's default)
_VIEW_RING = _VIEWS // 2


class PairFolderError(ValueError):
    """A folder of real training pairs that cannot be used; the message says why."""


@dataclass(frozen=True)
class Lighting:
    """One key light (and an optional fill light) and the camera's degradations (angles in radians)."""

    azimuth_rad: float
    elevation_rad: float
    colour: tuple[float, float, float]
    intensity: float
    ambient: float
    falloff_radius: float  # fraction of the patch diagonal
    hotspot: tuple[float, float]  # (y, x) as fractions of the patch, may lie outside
    specular: float
    shininess: float
    blur_px: float  # Gaussian sigma ("gaussian") or disk radius ("disk")
    vignetting: float
    noise_gain: float  # Poisson part: variance = gain * signal
    read_noise: float  # Gaussian part: standard deviation
    kind: str = "directional"  # one of LIGHT_KINDS
    tone: str = "gamma"  # "gamma" (x^(1/2.2)), "srgb" (piecewise sRGB) or "linear"
    blur_kind: str = "gaussian"  # "gaussian" or "disk"
    noise_corr_px: float = 0.0  # > 0: noise low-passed by this sigma (demosaicing-like), same variance
    fill: float = 0.0  # fill light's share of the key light (0: none)
    fill_azimuth_rad: float = 0.0
    fill_elevation_rad: float = math.pi / 4
    variant: str = "train"
    view_offset: tuple[int, int] = (0, 0)  # (du, dv) of the sub-aperture view in a 9x9 light field
    devignetted: bool = False  # the view was divided by a (slightly wrong) white image, as decoders do

    @property
    def condition(self) -> tuple[str, str]:
        """("dim"|"bright", "low"|"high") as in the split of Table 1."""
        return ("dim" if self.intensity < _DIM_BRIGHT_SPLIT else "bright",
                "low" if math.degrees(self.elevation_rad) < _LOW_HIGH_SPLIT_DEG else "high")


@dataclass(frozen=True)
class SkinPair:
    """An input view and its reference, float32 (H, W, 3) in [0, 1], with what made them.

    ``neighbour`` (optional): another view of the same scene under the same light with a
    parallax; ``flow`` (H, W, 2) float32, (dy, dx) px: ``neighbour(q) = input(q + flow(q))``
    up to noise.
    """

    input: np.ndarray
    target: np.ndarray
    seed: int
    lighting: Lighting | None
    name: str
    neighbour: np.ndarray | None = None
    flow: np.ndarray | None = None

    @property
    def condition(self) -> tuple[str, str] | None:
        return None if self.lighting is None else self.lighting.condition


def split_seeds(split: str, count: int, offset: int = 0) -> range:
    """The ``count`` seeds of ``split`` starting ``offset`` into its range."""
    if split not in SPLIT_SEEDS:
        raise ValueError(f"split must be one of {sorted(SPLIT_SEEDS)}, got {split!r}")
    lo, hi = SPLIT_SEEDS[split]
    if count < 0 or offset < 0 or lo + offset + count > hi:
        raise ValueError(f"{count} seeds from offset {offset} do not fit the {split} range {lo}..{hi}")
    return range(lo + offset, lo + offset + count)


def _check_variant(variant: str) -> None:
    if variant not in VARIANTS:
        raise ValueError(f"renderer variant must be one of {VARIANTS}, got {variant!r}")


def sample_lighting(seed: int, variant: str = "train", kind: str | None = None) -> Lighting:
    """Random light and camera for ``seed`` and renderer ``variant``; the condition is ``seed % 4``.

    ``kind`` forces the key light's kind (one of :data:`LIGHT_KINDS` or ``"diffuse"``, a soft
    frontal light: key at the zenith, an equal fill, no sheen): for paired-lighting scenes of the
    depth benchmark.  Everything else is drawn as without it.
    """
    _check_variant(variant)
    base = _sample_lighting(seed, variant)
    if kind is None:
        return base
    if kind not in (*LIGHT_KINDS, "diffuse"):
        raise ValueError(f"light kind must be one of {(*LIGHT_KINDS, 'diffuse')}, got {kind!r}")
    rng = np.random.default_rng([int(seed), 19, int(variant == "heldout")])
    if kind == "diffuse":
        return replace(base, kind=kind, elevation_rad=math.pi / 2, specular=0.05, fill=1.0, ambient=0.25,
                       falloff_radius=5.0, fill_elevation_rad=math.radians(float(rng.uniform(40.0, 70.0))))
    lo, hi = {"directional": (20.0, 70.0), "grazing": (4.0, 12.0), "flash": (76.0, 88.0)}[kind]
    light = replace(base, kind=kind, elevation_rad=math.radians(float(rng.uniform(lo, hi))))
    if kind == "flash":
        light = replace(light, specular=float(rng.uniform(0.8, 2.5)), shininess=float(rng.uniform(20.0, 120.0)),
                        hotspot=(float(0.5 + rng.normal(0, 0.15)), float(0.5 + rng.normal(0, 0.15))),
                        falloff_radius=float(rng.uniform(0.3, 0.9)))
    return light


def _sample_lighting(seed: int, variant: str) -> Lighting:
    held = variant == "heldout"
    rng = np.random.default_rng([int(seed), 7, int(held)])
    brightness, elevation = CONDITIONS[int(seed) % 4]
    intensity = (float(np.exp(rng.uniform(np.log(0.30), np.log(0.78)))) if brightness == "dim"
                 else float(rng.uniform(0.82, 1.6)))
    u = rng.uniform()
    if elevation == "low":
        kind = "grazing" if u < 0.4 else "directional"
        elev_deg = rng.uniform(4.0, 12.0) if kind == "grazing" else rng.uniform(12.0, 34.0)
    else:
        kind = "flash" if u < 0.35 else "directional"
        elev_deg = rng.uniform(76.0, 88.0) if kind == "flash" else rng.uniform(36.0, 75.0)
    warm = rng.uniform(-1.0, 1.0)
    colour = np.array([1.0 + 0.18 * warm, 1.0 + rng.uniform(-0.06, 0.06), 1.0 - 0.22 * warm])
    colour = colour / colour.mean()
    azimuth = rng.uniform(0.0, 2 * math.pi)
    toward = 0.6 * np.array([-math.sin(azimuth), -math.cos(azimuth)])  # hot spot on the lit side
    hotspot = (float(0.5 + toward[0] + rng.normal(0, 0.2)), float(0.5 + toward[1] + rng.normal(0, 0.2)))
    specular, shininess = float(rng.uniform(0.1, 0.8)), float(rng.uniform(10.0, 80.0))
    falloff = float(rng.uniform(0.4, 2.0))
    if kind == "flash":  # coaxial: sheen everywhere the skin faces the camera, strong falloff from the centre
        specular, shininess = float(rng.uniform(0.8, 2.5)), float(rng.uniform(20.0, 120.0))
        hotspot = (float(0.5 + rng.normal(0, 0.15)), float(0.5 + rng.normal(0, 0.15)))
        falloff = float(rng.uniform(0.3, 0.9))
    tone = str(rng.choice(["gamma", "linear"])) if not held else str(rng.choice(["srgb", "linear"], p=[0.6, 0.4]))
    return Lighting(
        azimuth_rad=float(azimuth), elevation_rad=math.radians(float(elev_deg)),
        colour=tuple(float(c) for c in colour), intensity=intensity,
        ambient=float(rng.uniform(0.02, 0.2)), falloff_radius=falloff, hotspot=hotspot,
        specular=specular, shininess=shininess,
        blur_px=float(rng.uniform(0.5, 1.6)) if held else float(rng.uniform(0.3, 1.5)),
        vignetting=float(rng.uniform(0.0, 0.45)),
        noise_gain=float(rng.uniform(0.0003, 0.006)), read_noise=float(rng.uniform(0.002, 0.012)),
        kind=kind, tone=tone, blur_kind="disk" if held else "gaussian",
        noise_corr_px=float(rng.uniform(0.5, 1.0)) if held else 0.0,
        fill=float(rng.uniform(0.15, 0.5)) if held else 0.0,
        fill_azimuth_rad=float(azimuth + math.pi + rng.uniform(-1.0, 1.0)),
        fill_elevation_rad=math.radians(float(rng.uniform(20.0, 60.0))),
        variant=variant,
        view_offset=(int(rng.integers(-_VIEW_RING, _VIEW_RING + 1)), int(rng.integers(-_VIEW_RING, _VIEW_RING + 1))),
        devignetted=bool(rng.uniform() < 0.5) if held else False,
    )


def _normals(height_m: np.ndarray, spacing_m: tuple[float, float]) -> np.ndarray:
    """Unit normals (H, W, 3) as (x, y, z) with z towards the camera."""
    gy, gx = np.gradient(height_m.astype(np.float64), spacing_m[0], spacing_m[1])
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _cast_shadow(height_m: np.ndarray, spacing_m: float, azimuth: float, elevation: float,
                 max_px: int = 48) -> np.ndarray:
    """Light visibility in [0, 1] by a horizon march towards the light (x right, y down)."""
    h = height_m.astype(np.float64)
    rows, cols = h.shape
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    dx, dy = math.cos(azimuth), math.sin(azimuth)
    rise = math.tan(elevation) * spacing_m
    margin = np.full(h.shape, -np.inf)
    step = 1.0
    t = step
    while t <= max_px:
        ahead = ndimage.map_coordinates(h, [yy + t * dy, xx + t * dx], order=1, mode="nearest")
        margin = np.maximum(margin, ahead - h - t * rise)
        t += step if t < 8 else 2.0
    return 1.0 / (1.0 + np.exp(np.clip(margin / 2e-6, -50, 50)))


def _tone(linear: np.ndarray, curve: str = "gamma") -> np.ndarray:
    x = np.clip(linear, 0.0, 1.0)
    if curve == "linear":
        return x
    if curve == "srgb":
        return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return x**_GAMMA


def _lambert_and_shadow(patch: SkinPatch, n: np.ndarray, azimuth: float, elevation: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ce = math.cos(elevation)
    light = np.array([ce * math.cos(azimuth), ce * math.sin(azimuth), math.sin(elevation)])
    lambert = np.clip(n @ light, 0.0, None)
    visible = _cast_shadow(patch.height_m, patch.spacing_m[1], azimuth, elevation)
    return light, lambert, visible


def scene_radiance(patch: SkinPatch, lighting: Lighting) -> np.ndarray:
    """Linear RGB radiance (H, W, 3) float64 of ``patch`` under ``lighting``, before the camera."""
    h, albedo = patch.height_m, patch.albedo.astype(np.float64)
    rows, cols = h.shape
    n = _normals(h, patch.spacing_m)
    light, lambert, visible = _lambert_and_shadow(patch, n, lighting.azimuth_rad, lighting.elevation_rad)
    half = light + np.array([0.0, 0.0, 1.0])
    half /= np.linalg.norm(half)
    spec = lighting.specular * patch.oiliness * np.clip(n @ half, 0.0, None) ** lighting.shininess
    yy, xx = np.mgrid[0:rows, 0:cols] / np.array([rows, cols]).reshape(2, 1, 1)
    d2 = ((yy - lighting.hotspot[0]) ** 2 + (xx - lighting.hotspot[1]) ** 2) / 2.0
    falloff = 1.0 / (1.0 + d2 / lighting.falloff_radius**2)
    irradiance = lighting.intensity * falloff * visible
    shading = irradiance * lambert
    if lighting.fill > 0:
        _, fill_lambert, fill_visible = _lambert_and_shadow(patch, n, lighting.fill_azimuth_rad,
                                                            lighting.fill_elevation_rad)
        shading = shading + lighting.fill * lighting.intensity * fill_lambert * fill_visible
    colour = np.asarray(lighting.colour)
    radiance = albedo * (lighting.ambient + shading[..., None] * colour)
    radiance += (irradiance * spec * (lambert > 0))[..., None] * colour
    return radiance


def _disk_blur(image: np.ndarray, radius_px: float) -> np.ndarray:
    """Defocus: the mean over a disk of ``radius_px`` (anti-aliased edge), per channel."""
    r = int(math.ceil(radius_px + 0.5))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    kernel = np.clip(radius_px + 0.5 - np.hypot(yy, xx), 0.0, 1.0)
    kernel /= kernel.sum()
    return np.stack([ndimage.convolve(image[..., c], kernel, mode="reflect") for c in range(image.shape[2])], axis=-1)


def camera_model(lighting: Lighting, base: CameraModel | None = None) -> CameraModel:
    """The :class:`depth.synthetic.camera.CameraModel` of ``lighting``'s view (the one camera model).

    The light-field camera's defaults (pixel size, corner-view gain, exposure) with the renderer's
    randomised field falloff (``vignetting``) and Poisson-Gaussian noise; decoded (devignetted)
    views with a white-image residue in the held-out variant.
    """
    return replace(base or CameraModel(), field_falloff=min(float(lighting.vignetting), 0.9),
                   noise_gain=float(lighting.noise_gain), noise_floor=float(lighting.read_noise),
                   devignetted=bool(lighting.devignetted))


def camera(radiance: np.ndarray, lighting: Lighting, seed: int, noise_seed: int | None = None,
           camera_base: CameraModel | None = None, n_views: int = _VIEWS) -> np.ndarray:
    """The Lytro camera of the light fields: optics blur, then :func:`depth.synthetic.camera.apply_camera`.

    Optics blur (Gaussian, or a defocus disk in the held-out variant); then the light-field camera
    model of :func:`camera_model` for the sub-aperture view ``lighting.view_offset`` of a 9x9 light
    field (its vignetting, exposure, Poisson-Gaussian noise, saturation at full scale, optional
    devignetting, 8-bit quantisation) - the same function the depth benchmark's light fields go
    through, so the generator is trained on the views the pipeline feeds it; then the tone curve
    (``lighting.tone``; ``linear`` is what the pipeline's views are) and 8 bits again (so the
    gamma-encoded half is quantised twice: coarser in the shadows than a camera's own encoding).  The
    held-out variant adds spatially correlated (demosaicing-like) noise before the camera.
    ``seed`` seeds the camera's random numbers unless ``noise_seed`` is given (the views of one
    light field share the vignetting but not the noise); ``camera_base`` / ``n_views``: the light
    field's camera and size (default: the light fields' defaults); returns float32 (H, W, 3) in [0, 1].
    """
    from depth.synthetic.camera import apply_camera

    rng = np.random.default_rng([int(seed if noise_seed is None else noise_seed), 11])
    if lighting.blur_kind == "disk":
        out = _disk_blur(radiance, lighting.blur_px)
    else:
        out = ndimage.gaussian_filter(radiance, sigma=(lighting.blur_px, lighting.blur_px, 0), mode="reflect")
    if lighting.noise_corr_px > 0:  # demosaicing-like: correlated over neighbours
        noise = ndimage.gaussian_filter(rng.standard_normal(out.shape), (lighting.noise_corr_px, lighting.noise_corr_px, 0))
        noise /= max(float(noise.std()), 1e-12)
        out = out + noise * np.sqrt(lighting.noise_gain * np.clip(out, 0, None) + lighting.read_noise**2)
    du, dv = lighting.view_offset
    linear = apply_camera(np.clip(out, 0.0, None), camera_model(lighting, camera_base), n_views, du, dv, rng)
    if lighting.tone == "linear":
        return linear.astype(np.float32)
    return (np.round(_tone(linear, lighting.tone) * 255.0) / 255.0).astype(np.float32)


def render_input(patch: SkinPatch, lighting: Lighting, seed: int) -> np.ndarray:
    """The light-sensitive view of ``patch`` under ``lighting`` (float32 (H, W, 3), 8-bit levels)."""
    return camera(scene_radiance(patch, lighting), lighting, seed)


def render_target(patch: SkinPatch, cavity_sigma_px: float = 4.0, cavity_strength: float = 0.9,
                  optics_blur_px: float = 1.0, unsharp_amount: float = 0.6, unsharp_sigma_px: float = 2.0,
                  exposure: float = 0.42) -> np.ndarray:
    """The illumination-insensitive, texture-enhanced reference of ``patch`` (float32 (H, W, 3))."""
    h = patch.height_m.astype(np.float64)
    n = _normals(h, patch.spacing_m)
    shading = 0.75 + 0.25 * n[..., 2]
    cavity = np.clip(ndimage.gaussian_filter(h, cavity_sigma_px, mode="reflect") - h, 0.0, None)
    enhance = np.exp(-cavity_strength * cavity / 45e-6)
    linear = patch.albedo.astype(np.float64) * (shading * enhance)[..., None]
    linear *= exposure / max(float(linear.mean()), 1e-6)  # auto-exposed reference camera
    linear = ndimage.gaussian_filter(linear, sigma=(optics_blur_px, optics_blur_px, 0), mode="reflect")
    toned = _tone(linear)
    blurred = ndimage.gaussian_filter(toned, sigma=(unsharp_sigma_px, unsharp_sigma_px, 0), mode="reflect")
    return np.clip(toned + unsharp_amount * (toned - blurred), 0.0, 1.0).astype(np.float32)


def _skin_parameters(seed: int, variant: str = "train") -> tuple[SkinParameters, float]:
    """Per-seed variation of the skin (tone, melanin, relief) and of the magnification (m/px)."""
    held = variant == "heldout"
    rng = np.random.default_rng([int(seed), 3, int(held)])
    tone = rng.uniform(0.40, 1.18) if held else rng.uniform(0.45, 1.15)
    base = np.clip(np.array([0.78, 0.58, 0.48]) * tone * np.array([1.0, rng.uniform(0.92, 1.05), rng.uniform(0.9, 1.08)]), 0.05, 0.95)
    params = SkinParameters(
        furrow_spacing_m=float(rng.uniform(0.35e-3, 0.8e-3) if held else rng.uniform(0.4e-3, 0.75e-3)),
        furrow_depth_m=float(rng.uniform(20e-6, 75e-6) if held else rng.uniform(25e-6, 65e-6)),
        n_wrinkles=int(rng.integers(0, 5)),
        wrinkle_depth_m=float(rng.uniform(50e-6, 130e-6)),
        pore_density_per_mm2=float(rng.uniform(0.5, 2.0)),
        dome_height_m=float(rng.uniform(150e-6, 500e-6)),
        base_albedo=tuple(float(b) for b in base),
        melanin=float(rng.uniform(0.05, 0.45)),
        redness=float(rng.uniform(0.04, 0.18)),
    )
    spacing = rng.uniform(25e-6, 80e-6) if held else np.exp(rng.uniform(np.log(20e-6), np.log(65e-6)))
    return params, float(spacing)


def skin_for_seed(seed: int, shape: tuple[int, int], variant: str = "train") -> SkinPatch:
    """The skin patch of ``seed`` (parameters and magnification vary with the seed and variant)."""
    _check_variant(variant)
    params, spacing = _skin_parameters(seed, variant)
    return generate_skin(shape, spacing, int(seed), params)


def _neighbour_flow(height_m: np.ndarray, rng: np.random.Generator, iterations: int = 8) -> np.ndarray:
    """Flow (H, W, 2) (dy, dx) px of a random neighbour view: ``p = q + d(p) (du, dv)`` (HCI warp).

    The disparity spans 0.2-1.2 px over the patch's relief; the view offset (du, dv) is a
    random integer pair within +-3 (not both 0).
    """
    import cv2

    h = height_m.astype(np.float64)
    span = float(h.max() - h.min()) or 1.0
    disparity = ((h - 0.5 * (h.max() + h.min())) / span * rng.uniform(0.2, 1.2)).astype(np.float32)
    du, dv = 0, 0
    while du == 0 and dv == 0:
        du, dv = (int(x) for x in rng.integers(-3, 4, 2))
    rows, cols = h.shape
    qy, qx = np.meshgrid(np.arange(rows, dtype=np.float32), np.arange(cols, dtype=np.float32), indexing="ij")
    py, px = qy.copy(), qx.copy()
    for _ in range(iterations):
        d = cv2.remap(disparity, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        py, px = qy + d * np.float32(du), qx + d * np.float32(dv)
    return np.stack([py - qy, px - qx], axis=-1)


def _warp(image: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """``image(q + flow(q))`` sampled bicubically (reflecting borders)."""
    import cv2

    rows, cols = flow.shape[:2]
    qy, qx = np.meshgrid(np.arange(rows, dtype=np.float32), np.arange(cols, dtype=np.float32), indexing="ij")
    return cv2.remap(np.asarray(image, np.float32), qx + flow[..., 1], qy + flow[..., 0], cv2.INTER_CUBIC,
                     borderMode=cv2.BORDER_REFLECT_101)


def make_pair(seed: int, shape: tuple[int, int] = (128, 128), variant: str = "train",
              with_neighbour: bool = False) -> SkinPair:
    """The (input, target) pair of ``seed``: skin, lighting and noise all follow from it.

    ``with_neighbour`` adds a second view with parallax and its flow (see :class:`SkinPair`).
    """
    margin = 8  # rendered larger and cropped so blur and shadows have context at the border
    patch = skin_for_seed(seed, (shape[0] + 2 * margin, shape[1] + 2 * margin), variant)
    lighting = sample_lighting(seed, variant)
    crop = (slice(margin, margin + shape[0]), slice(margin, margin + shape[1]))
    radiance = scene_radiance(patch, lighting)
    neighbour = flow = None
    if with_neighbour:
        full_flow = _neighbour_flow(patch.height_m, np.random.default_rng([int(seed), 17]))
        neighbour = camera(np.clip(_warp(radiance, full_flow), 0, None), lighting, seed, noise_seed=seed + 1)[crop]
        flow = full_flow[crop].astype(np.float32)
    return SkinPair(input=camera(radiance, lighting, seed)[crop], target=render_target(patch)[crop],
                    seed=int(seed), lighting=lighting, name=f"seed{seed}", neighbour=neighbour, flow=flow)


def render_lightfield(seed: int, shape: tuple[int, int] = (96, 96), kind: str | None = None,
                      variant: str = "heldout", n_views: int = 9, supersample: int = 2,
                      camera_base: CameraModel | None = None) -> "LightField":
    """A light field of this renderer (``variant``, default the held-out one) with its true disparity.

    The skin patch and lighting of ``seed`` (the light's ``kind`` forced when given, see
    :func:`sample_lighting`), rendered on a grid ``supersample`` times finer than the views at
    the light-field camera's pixel size, warped into ``n_views`` x ``n_views`` views by the true
    disparity (:func:`depth.synthetic.lightfield.warp_view`, HCI convention), area-downsampled,
    then this renderer's optics and the light-field camera (:func:`camera`, linear 8-bit views,
    each view with its own vignetting position and noise).  The ground truth is the centre view's
    disparity (px); the metadata carry the optical scale only.  The depth benchmark's evaluation
    of the CGAN chain on the held-out renderer (``python -m depth.bench.normalise --renderer
    heldout``) uses it.
    """
    import cv2

    from depth.lightfield.model import LightField
    from depth.synthetic.lightfield import disparity_from_height, warp_view

    _check_variant(variant)
    cam = camera_base or CameraModel()
    rows, cols = shape
    s = int(supersample)
    params, _ = _skin_parameters(seed, variant)
    patch = generate_skin((rows * s, cols * s), cam.spacing_m / s, int(seed), params)
    lighting = replace(sample_lighting(seed, variant, kind), tone="linear", blur_px=0.0 if variant == "train" else 0.5)
    radiance = scene_radiance(patch, lighting).astype(np.float32)
    disp_out = disparity_from_height(patch.height_m, cam.depth_per_disparity_m)
    centre = n_views // 2
    views = np.empty((n_views, n_views, rows, cols, 3), dtype=np.float32)
    for u in range(n_views):
        for v in range(n_views):
            view = warp_view(radiance, disp_out * s, u - centre, v - centre)
            if s > 1:
                view = cv2.resize(view, (cols, rows), interpolation=cv2.INTER_AREA)
            views[u, v] = camera(view.astype(np.float64), replace(lighting, view_offset=(u - centre, v - centre)), seed,
                                 noise_seed=int(seed) * 1000 + u * n_views + v, camera_base=cam, n_views=n_views)
    truth = disp_out.reshape(rows, s, cols, s).mean(axis=(1, 3)).astype(np.float32)
    meta = {"source": "depth.synthetic.skin_images.render_lightfield", **cam.metadata(), "light": lighting.kind,
            "renderer_variant": variant, "seed": int(seed)}
    return LightField(views=np.round(views * 255.0).astype(np.uint8), metadata=meta, ground_truth=truth)


def make_pairs(seeds: range | list[int], shape: tuple[int, int] = (128, 128), progress: bool = False,
               variant: str = "train", with_neighbour: bool = False) -> list[SkinPair]:
    """:func:`make_pair` for every seed (tqdm progress on stderr when ``progress``)."""
    seeds = list(seeds)
    if progress:
        from tqdm import tqdm

        seeds = tqdm(seeds, desc=f"rendering skin pairs ({variant})", unit="pair")
    return [make_pair(s, shape, variant, with_neighbour) for s in seeds]


def stack_pairs(pairs: list[SkinPair]) -> tuple[np.ndarray, np.ndarray]:
    """Inputs and targets of equally sized pairs as two float32 arrays (N, H, W, 3)."""
    if not pairs:
        raise ValueError("no pairs to stack")
    return np.stack([p.input for p in pairs]), np.stack([p.target for p in pairs])


def stack_neighbours(pairs: list[SkinPair]) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour views (N, H, W, 3) and flows (N, H, W, 2) of pairs made ``with_neighbour``."""
    if not pairs or any(p.neighbour is None for p in pairs):
        raise ValueError("stack_neighbours needs pairs made with_neighbour=True")
    return np.stack([p.neighbour for p in pairs]), np.stack([p.flow for p in pairs])


def _image_files(folder: Path) -> dict[str, Path]:
    return {p.stem: p for p in sorted(folder.iterdir()) if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES}


def load_pair_folder(folder: str | os.PathLike) -> list[SkinPair]:
    """Read real pairs from ``folder/input/NAME.ext`` and ``folder/reference/NAME.ext``.

    Names are matched by file stem (``a.png`` pairs with ``a.tif``); 8- and 16-bit images are
    accepted.  Raises :class:`PairFolderError` for a missing or empty folder, unmatched names,
    or pairs of different sizes.
    """
    root = Path(folder)
    inp_dir, ref_dir = root / "input", root / "reference"
    for d in (inp_dir, ref_dir):
        if not d.is_dir():
            raise PairFolderError(f"pair folder {root}: missing sub-folder {d.name}/ (need input/ and reference/)")
    inputs, refs = _image_files(inp_dir), _image_files(ref_dir)
    if not inputs:
        raise PairFolderError(f"pair folder {root}: no images in {inp_dir}")
    if not refs:
        raise PairFolderError(f"pair folder {root}: no images in {ref_dir}")
    missing = sorted(set(inputs) ^ set(refs))
    if missing:
        raise PairFolderError(f"pair folder {root}: names without a partner: {', '.join(missing[:5])}"
                              + (" ..." if len(missing) > 5 else ""))
    pairs = []
    for name in sorted(inputs):
        a, _ = read_rgb_image(inputs[name])
        b, _ = read_rgb_image(refs[name])
        if a.shape != b.shape:
            raise PairFolderError(f"pair {name!r}: input {a.shape[:2]} and reference {b.shape[:2]} differ in size")
        pairs.append(SkinPair(input=a, target=b, seed=-1, lighting=None, name=name))
    return pairs


def describe_generator() -> dict:
    """Versions and split seeds, for model cards."""
    return {"skin_images_version": SKIN_IMAGES_VERSION, "skin_model_version": SKIN_MODEL_VERSION,
            "split_seeds": {k: list(v) for k, v in SPLIT_SEEDS.items()}}
