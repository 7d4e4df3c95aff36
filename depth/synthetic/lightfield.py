"""Lytro-like light fields of skin with exact ground-truth disparity, through one camera model.

A skin patch from :func:`depth.synthetic.skin_model.generate_skin` (dome, furrows, wrinkles, micro-relief,
pores, albedo, oiliness) is rendered into ``n_views × n_views`` sub-aperture views by the camera
of :mod:`depth.synthetic.camera` (the only source of optics in :mod:`depth.synthetic`):

1. **Geometry -> disparity.**  Height ``h`` (m) becomes disparity
   ``d = (h - h_mid) / camera.depth_per_disparity_m`` (px), ``h_mid`` the middle of the patch's
   height range; with the Lytro camera (1.4° between views, 30 µm pixels) the skin's relief
   spans a few tenths of a pixel.  Higher skin (nearer the camera) has larger disparity, as in
   the HCI convention.
2. **Radiance.**  Per view, on a grid ``supersample`` times finer than the output:
   albedo (optionally blurred by subsurface scattering, ``subsurface_blur_m``) x shading +
   specular.  Lights (:data:`LIGHTS`):

   * ``diffuse`` - sky-like irradiance ``(1 + n_z)/2`` with cavity darkening;
   * ``directional`` - Lambert for a light at ``light_azimuth_deg`` / ``light_elevation_deg``
     with cast shadows (ray-marched over the heightfield) and Blinn-Phong highlights scaled by
     the oiliness map, evaluated for *each view's* direction (view-dependent, as real skin);
   * ``grazing`` - the same with the light ``grazing_elevation_deg`` above the skin: long cast
     shadows, little ambient light;
   * ``flash`` - a light beside the lens (``flash_offset_deg`` off the optical axis) with a
     strong, sharp sheen (``flash_specular``) that saturates and moves between views.

   ``light_falloff`` darkens the irradiance across the patch as a near point source does
   (cos/r² law, the given share lost at the far corner).
3. **Warping with the true disparity** (HCI convention: a centre-view point ``p`` appears in view
   (u, v) at ``p - d(p) (u - uc, v - vc)``): each output pixel ``q`` of view (u, v) shows the
   surface point ``p`` solving ``p = q + d(p) (u - uc, v - vc)``, found by fixed-point iteration,
   sampled bicubically.
4. **Camera.**  Area-downsampling by ``supersample`` (pixel integration), then
   :func:`depth.synthetic.camera.apply_camera` (per-view vignetting that moves with the view,
   exposure and white-balance jitter, Poisson-Gaussian noise, saturation, optional devignetting
   with residue, 8-bit quantisation), or with ``camera.lenslet`` the raw lenslet synthesiser and
   the decoder (:func:`depth.synthetic.camera.render_through_lenslets`; 13x13 source views are
   rendered so that the lenslet disc is covered, and the decoder keeps 9x9).

The ground truth is the centre view's disparity at the output pixels (the block mean of the
fine disparity field).  The metadata carries the optical scale only (``spacing_m``,
``depth_per_disparity_m``), never the disparity range or anything else the pipeline estimates.
Everything is deterministic from ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import cv2
import numpy as np
from scipy import ndimage

from depth.lightfield.model import LightField
from depth.synthetic.camera import CameraModel, apply_camera, render_through_lenslets
from depth.synthetic.skin_model import SkinParameters, generate_skin

__all__ = ["SynthConfig", "synthesize_lightfield", "warp_view", "disparity_from_height",
           "LIGHTS"]

LIGHTS = ("diffuse", "directional", "grazing", "flash")
#: Source views rendered for the lenslet route (they must cover the lenslet disc).
LENSLET_SOURCE_VIEWS = 13


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of :func:`synthesize_lightfield` (lengths in metres, angles in degrees)."""

    shape: tuple[int, int] = (128, 128)  # output view size (rows, cols), px
    n_views: int = 9  # views per angular dimension (odd)
    camera: CameraModel = field(default_factory=CameraModel)
    supersample: int = 2  # rendering grid is this much finer; views are area-downsampled
    light: str = "diffuse"  # one of LIGHTS
    light_azimuth_deg: float = 35.0  # directional / grazing light: azimuth from +x towards +y
    light_elevation_deg: float = 40.0  # directional light: elevation above the skin plane
    grazing_elevation_deg: float = 15.0  # grazing light: elevation above the skin plane
    flash_offset_deg: float = 8.0  # flash: angle between the flash and the optical axis
    flash_specular: float = 2.5  # flash: sheen strength at oiliness 1
    flash_shininess: float = 60.0  # flash: Blinn-Phong exponent (a sharp sheen)
    specular: float = 0.6  # directional / grazing: Blinn-Phong strength at oiliness 1
    shininess: float = 20.0  # Blinn-Phong exponent
    light_falloff: float = 0.0  # share of the irradiance lost at the far corner (near point source)
    subsurface_blur_m: float = 0.0  # Gaussian sigma of the albedo's subsurface blur
    seed: int = 0
    skin: SkinParameters = field(default_factory=SkinParameters)
    # Optical-scale overrides (m).  Given, they set the camera's pixel size and its view angle
    # (``atan(spacing / depth_per_disparity)``), so the camera stays one consistent model; after
    # construction both hold the camera's values.  (``replace(cfg, camera=...)`` keeps these two:
    # pass them as None to take the new camera's.)
    spacing_m: float | None = None
    depth_per_disparity_m: float | None = None

    def __post_init__(self) -> None:
        camera = self.camera
        if self.spacing_m is not None:
            if not 0.0 < self.spacing_m < 1e-3:
                raise ValueError(f"spacing_m must be a pixel size in metres, got {self.spacing_m}")
            camera = replace(camera, spacing_m=float(self.spacing_m))
        if self.depth_per_disparity_m is not None:
            if not self.depth_per_disparity_m > 0:
                raise ValueError(f"depth_per_disparity_m must be positive, got {self.depth_per_disparity_m}")
            angle = math.degrees(math.atan(camera.spacing_m / float(self.depth_per_disparity_m)))
            camera = replace(camera, view_angle_step_deg=angle)
        object.__setattr__(self, "camera", camera)
        object.__setattr__(self, "spacing_m", camera.spacing_m)
        object.__setattr__(self, "depth_per_disparity_m", camera.depth_per_disparity_m)
        if self.light not in LIGHTS:
            raise ValueError(f"light must be one of {LIGHTS}, got {self.light!r}")
        if self.n_views < 3 or self.n_views % 2 == 0:
            raise ValueError(f"n_views must be odd and >= 3, got {self.n_views}")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")
        if not 0.0 <= self.light_falloff < 1.0:
            raise ValueError(f"light_falloff must lie in [0, 1), got {self.light_falloff}")
        if self.subsurface_blur_m < 0:
            raise ValueError(f"subsurface_blur_m must be >= 0, got {self.subsurface_blur_m}")


def disparity_from_height(height_m: np.ndarray, depth_per_disparity_m: float) -> np.ndarray:
    """Disparity (px) of a height map: ``(h - h_mid) / depth_per_disparity_m``, float64."""
    h = np.asarray(height_m, dtype=np.float64)
    mid = 0.5 * (float(h.max()) + float(h.min()))
    return (h - mid) / depth_per_disparity_m


def warp_view(radiance: np.ndarray, disparity: np.ndarray, du: float, dv: float,
              iterations: int = 8) -> np.ndarray:
    """Render view (u, v) at offset (du, dv) from the centre by warping with ``disparity``.

    ``radiance`` (H, W[, C]) and ``disparity`` (H, W) px are given on the centre view's grid;
    output pixel q shows the point p with ``p - d(p) (du, dv) = q`` (HCI convention).
    """
    h, w = disparity.shape
    disp = np.asarray(disparity, dtype=np.float32)
    qy, qx = np.meshgrid(np.arange(h, dtype=np.float32), np.arange(w, dtype=np.float32), indexing="ij")
    py, px = qy.copy(), qx.copy()
    for _ in range(iterations):
        d = cv2.remap(disp, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        py = qy + d * np.float32(du)
        px = qx + d * np.float32(dv)
    return cv2.remap(np.asarray(radiance, dtype=np.float32), px, py, cv2.INTER_CUBIC,
                     borderMode=cv2.BORDER_REFLECT_101)


def _normals(height_m: np.ndarray, spacing_m: float) -> np.ndarray:
    gy, gx = np.gradient(height_m.astype(np.float64), spacing_m)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _cast_shadow(height_m: np.ndarray, spacing_m: float, azimuth: float, elevation: float) -> np.ndarray:
    """1 where lit, 0 in shadow: march towards the light over the heightfield."""
    h = height_m.astype(np.float64)
    step = np.array([math.sin(azimuth), math.cos(azimuth)])  # (dy, dx) per pixel towards the light
    rise = spacing_m * math.tan(elevation)
    span = float(h.max() - h.min())
    n_steps = int(min(max(h.shape), math.ceil(span / max(rise, 1e-12)))) + 1
    yy, xx = np.meshgrid(np.arange(h.shape[0], dtype=np.float32), np.arange(h.shape[1], dtype=np.float32),
                         indexing="ij")
    lit = np.ones(h.shape, dtype=bool)
    h32 = h.astype(np.float32)
    for t in range(1, n_steps):
        other = cv2.remap(h32, xx + np.float32(t * step[1]), yy + np.float32(t * step[0]),
                          cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        lit &= other <= h32 + np.float32(t * rise)
    # Soften the shadow edge a little (penumbra of an extended source).
    return ndimage.gaussian_filter(lit.astype(np.float64), 0.7)


def _view_direction(du: float, dv: float, step_rad: float) -> np.ndarray:
    """Unit vector from the surface towards view (u, v)'s centre of projection."""
    vec = np.array([dv * math.tan(step_rad), du * math.tan(step_rad), 1.0])
    return vec / np.linalg.norm(vec)


def _falloff(shape: tuple[int, int], loss: float, azimuth: float) -> np.ndarray:
    """Irradiance factor of a near point source (cos/r² law): 1 under the source (at one edge of
    the patch, towards ``azimuth``), ``1 - loss`` at the farthest corner."""
    rows, cols = shape
    yy, xx = np.meshgrid(np.linspace(-1.0, 1.0, rows), np.linspace(-1.0, 1.0, cols), indexing="ij")
    ly, lx = math.sin(azimuth), math.cos(azimuth)
    r2 = (yy - ly) ** 2 + (xx - lx) ** 2
    if loss <= 0:
        return np.ones(shape)
    a = ((1.0 - loss) ** (-2.0 / 3.0) - 1.0) / float(r2.max())
    return (1.0 + a * r2) ** -1.5


def _shading(c: SynthConfig, height: np.ndarray, normals: np.ndarray, oiliness: np.ndarray,
             fine_spacing: float) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, float]:
    """Irradiance (H, W), light direction (or None), specular strength map (or None), exponent."""
    if c.light == "diffuse":
        cavity = height - ndimage.gaussian_filter(height, 120e-6 / fine_spacing)
        return 0.5 * (1.0 + normals[..., 2]) * np.clip(1.0 + cavity / 150e-6, 0.6, 1.1), None, None, c.shininess
    if c.light == "flash":
        off = math.radians(c.flash_offset_deg)
        light_vec = np.array([math.sin(off), 0.0, math.cos(off)])
        lambert = np.clip(normals @ light_vec, 0.0, None)
        return 0.08 + 0.95 * lambert, light_vec, c.flash_specular * oiliness, c.flash_shininess
    elevation = c.grazing_elevation_deg if c.light == "grazing" else c.light_elevation_deg
    az, el = math.radians(c.light_azimuth_deg), math.radians(elevation)
    light_vec = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    lambert = np.clip(normals @ light_vec, 0.0, None)
    shadow = _cast_shadow(height, fine_spacing, az, el)
    ambient, gain = (0.06, 0.85 / max(math.sin(el), 0.2)) if c.light == "grazing" else (0.15, 1.1)
    return ambient + gain * lambert * shadow, light_vec, c.specular * oiliness * shadow, c.shininess


def camera_rng(seed: int) -> np.random.Generator:
    """The generator of a light field's camera noise and per-view draws (views in row-major order,
    :func:`depth.synthetic.camera.draw_view` each)."""
    return np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))


def synthesize_lightfield(config: SynthConfig | None = None) -> LightField:
    """Render a skin light field (U = V = ``n_views``) with ground truth; see the module doc."""
    c = config or SynthConfig()
    cam = c.camera
    s = c.supersample
    rows, cols = c.shape
    fine_spacing = cam.spacing_m / s
    patch = generate_skin((rows * s, cols * s), fine_spacing, c.seed, c.skin)
    height = patch.height_m.astype(np.float64)
    disp_out = disparity_from_height(height, cam.depth_per_disparity_m)  # in output px
    disp_fine = disp_out * s
    normals = _normals(height, fine_spacing)
    albedo = patch.albedo.astype(np.float64)
    if c.subsurface_blur_m > 0:
        albedo = ndimage.gaussian_filter(albedo, (c.subsurface_blur_m / fine_spacing,) * 2 + (0,))
    irradiance, light_vec, specular_map, shininess = _shading(c, height, normals,
                                                              patch.oiliness.astype(np.float64), fine_spacing)
    falloff = _falloff(height.shape, c.light_falloff, math.radians(c.light_azimuth_deg))
    diffuse = albedo * (irradiance * falloff)[..., None]
    rng = camera_rng(c.seed)
    n = LENSLET_SOURCE_VIEWS if cam.lenslet else c.n_views
    centre = n // 2
    views = np.empty((n, n, rows, cols, 3), dtype=np.float32)
    step = cam.view_angle_step_rad
    for u in range(n):
        for v in range(n):
            du, dv = u - centre, v - centre
            radiance = diffuse
            if light_vec is not None:
                half = light_vec + _view_direction(du, dv, step)
                half /= np.linalg.norm(half)
                spec = specular_map * falloff * np.clip(normals @ half, 0.0, None) ** shininess
                radiance = diffuse + spec[..., None]
            view = warp_view(radiance.astype(np.float32), disp_fine, du, dv)
            if s > 1:
                view = cv2.resize(view, (cols, rows), interpolation=cv2.INTER_AREA)
            views[u, v] = view if cam.lenslet else apply_camera(view, cam, c.n_views, du, dv, rng)
    truth = disp_out.reshape(rows, s, cols, s).mean(axis=(1, 3)).astype(np.float32)
    validity = None
    if cam.lenslet:
        views, validity, truth = render_through_lenslets(views, truth, cam, c.seed)
    meta = {
        "source": "depth.synthetic.lightfield",
        **cam.metadata(),
        "light": c.light,
        "seed": c.seed,
        "synth_config": {k: v for k, v in asdict(c).items() if k != "skin"},
    }
    return LightField(views=np.round(views * 255.0).astype(np.uint8), metadata=meta, ground_truth=truth,
                      validity=validity)
