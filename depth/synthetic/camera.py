"""One camera model for every generator and benchmark: a first-generation Lytro over skin.

Everything :mod:`depth.synthetic` renders goes through :class:`CameraModel`; the numbers below
are its defaults and where they come from.

Geometry
    Neighbouring sub-aperture views look at the skin from directions ``view_angle_step_deg``
    apart (1.4°: a first-generation Lytro at macro distance, about 1.3-1.5° between views, the
    same step the skin's highlight model uses).  A surface point ``h`` metres above the focal
    plane moves by ``h tan(step) / spacing_m`` pixels between neighbouring views, so the height
    per pixel of disparity is ``spacing_m / tan(step)`` (1.23 mm at 30 µm pixels): the skin's
    relief (a few hundred µm) spans a few tenths of a pixel.  :attr:`depth_per_disparity_m` is
    the only optical scale a generator may write into a file's metadata besides the spacing.
Vignetting per view, as a lenslet camera has it
    A view collects the light of one position of the main-lens aperture; views near the rim of
    each lenslet's disc are darker (``corner_view_gain`` = 0.5 for the corner views of 9x9)
    and the falloff across a view (a cos⁴ law reaching ``field_falloff`` at the view's
    corners) is centred where the view's aperture position projects, so it moves with the view
    (``falloff_shift`` of the half-width per view step of the outermost ring).
Devignetting
    ``devignetted=True`` divides by an estimate of the vignetting that is off by a smooth
    residue of up to ``devignetting_residue`` (white image taken at another zoom/focus), after
    the noise: dark corners come out with amplified noise, as in decoded Lytro views.
Exposure and white balance
    Each view gets a gain ``1 + U(-exposure_jitter, exposure_jitter)`` and per-channel gains
    within ``white_balance_jitter``: the per-view automatic corrections of a decoder.
Noise, saturation, quantisation
    Poisson-Gaussian noise (variance ``noise_gain`` x signal + ``noise_floor``²), clipping at
    full scale (saturation) and 8-bit quantisation.
Lenslet route
    ``lenslet=True`` renders the views through the raw hexagonal lenslet synthesiser
    (:mod:`depth.synthetic.lenslet`: Bayer mosaic, lenslet discs, sensor vignetting) and decodes
    them with :func:`depth.lightfield.decode.decode_lenslet` (demosaicing, devignetting by the
    white image, hexagonal -> rectangular resampling); see :func:`render_through_lenslets`.

Deterministic from the seeds given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# the real camera's optics (light-field input), rendered with by every generator
from depth.lightfield.lytro_optics import LYTRO_SPACING_M, LYTRO_VIEW_ANGLE_STEP_DEG, lytro_depth_per_disparity_m

__all__ = ["CameraModel", "ViewDraws", "draw_view", "LYTRO_VIEW_ANGLE_STEP_DEG", "LYTRO_SPACING_M", "lytro_depth_per_disparity_m",
           "view_vignetting", "apply_camera", "render_through_lenslets"]


@dataclass(frozen=True)
class CameraModel:
    """The camera every generator renders through (module docstring); lengths in metres."""

    spacing_m: float = LYTRO_SPACING_M
    view_angle_step_deg: float = LYTRO_VIEW_ANGLE_STEP_DEG
    corner_view_gain: float = 0.5  # brightness of the corner views relative to the centre view
    field_falloff: float = 0.25  # brightness lost at a view's corners (cos^4 law)
    falloff_shift: float = 0.5  # falloff centre shift, half-widths, of the outermost ring of views
    devignetted: bool = False
    devignetting_residue: float = 0.05  # largest relative error of the devignetting's white image
    exposure_jitter: float = 0.0  # per-view gain within ±this
    white_balance_jitter: float = 0.0  # per-view, per-channel gain within ±this
    exposure: float = 0.85  # overall gain before noise
    noise_gain: float = 4e-4  # Poisson part: variance per unit signal
    noise_floor: float = 3e-3  # Gaussian read noise (standard deviation)
    lenslet: bool = False  # render through the raw lenslet synthesiser and decode
    lenslet_noise: float = 0.003  # raw-sensor noise of the lenslet route (fraction of full scale)

    def __post_init__(self) -> None:
        if not 0.0 < self.view_angle_step_deg < 30.0:
            raise ValueError(f"CameraModel.view_angle_step_deg must lie in (0, 30), got {self.view_angle_step_deg}")
        if not 0.0 < self.spacing_m < 1e-3:
            raise ValueError(f"CameraModel.spacing_m must be a pixel size in metres, got {self.spacing_m}")
        if not 0.0 < self.corner_view_gain <= 1.0:
            raise ValueError(f"CameraModel.corner_view_gain must lie in (0, 1], got {self.corner_view_gain}")
        for name in ("field_falloff", "devignetting_residue", "exposure_jitter", "white_balance_jitter"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"CameraModel.{name} must lie in [0, 1), got {getattr(self, name)}")

    @property
    def depth_per_disparity_m(self) -> float:
        """Height per pixel of disparity (m) of this camera."""
        return lytro_depth_per_disparity_m(self.spacing_m, self.view_angle_step_deg)

    @property
    def view_angle_step_rad(self) -> float:
        return math.radians(self.view_angle_step_deg)

    def metadata(self) -> dict:
        """What a file may say about this camera: optical scale only (spacing, height per px)."""
        return {"spacing_m": [self.spacing_m, self.spacing_m], "depth_per_disparity_m": self.depth_per_disparity_m}


def view_vignetting(camera: CameraModel, n_views: int, shape: tuple[int, int], du: int, dv: int) -> np.ndarray:
    """The brightness factor (H, W) of view (du, dv) from the centre (module docstring)."""
    rows, cols = shape
    ring = max(n_views // 2, 1)
    rho2 = (du * du + dv * dv) / (2.0 * ring * ring)  # 1 at the corner views
    view_gain = 1.0 - (1.0 - camera.corner_view_gain) * rho2
    yy, xx = np.meshgrid(np.linspace(-1.0, 1.0, rows), np.linspace(-1.0, 1.0, cols), indexing="ij")
    cy, cx = camera.falloff_shift * du / ring, camera.falloff_shift * dv / ring
    r2 = ((yy - cy) ** 2 + (xx - cx) ** 2) / 2.0  # 1 at a view's corner for the centre view
    # cos^4 law: tan(theta) = r tan(theta_max), with cos^4(theta_max) = 1 - field_falloff
    tan_max2 = (1.0 - camera.field_falloff) ** -0.5 - 1.0
    field = 1.0 / (1.0 + r2 * tan_max2) ** 2
    return view_gain * field


def _smooth_residue(rng: np.random.Generator, shape: tuple[int, int], amplitude: float) -> np.ndarray:
    """A smooth relative error field within ±amplitude (low-order polynomial in x, y)."""
    rows, cols = shape
    yy, xx = np.meshgrid(np.linspace(-1.0, 1.0, rows), np.linspace(-1.0, 1.0, cols), indexing="ij")
    terms = np.stack([xx, yy, xx * yy, xx * xx - 0.5, yy * yy - 0.5])
    field = np.tensordot(rng.uniform(-1.0, 1.0, terms.shape[0]), terms, axes=1)
    peak = float(np.abs(field).max()) or 1.0
    return 1.0 + amplitude * field / peak


@dataclass(frozen=True)
class ViewDraws:
    """One view's random numbers, drawn in the renderer's order (:func:`draw_view`)."""

    exposed_vignetting: np.ndarray  # (H, W): exposure x vignetting
    balance: np.ndarray  # (3,) white-balance gains
    noise: np.ndarray  # (H, W, 3) standard normal
    residue: np.ndarray  # (H, W) the devignetting's relative error field

    @property
    def gain(self) -> np.ndarray:
        """(H, W, 3) the view's gain before the noise: vignetting x exposure x white balance."""
        return self.exposed_vignetting[..., None] * self.balance


def draw_view(camera: CameraModel, n_views: int, shape: tuple[int, int], du: int, dv: int,
              rng: np.random.Generator) -> ViewDraws:
    """View (du, dv)'s gain and the random numbers :func:`apply_camera` uses, from ``rng`` in its
    order (exposure, white balance, noise, residue): the one place that order lives, so that a
    benchmark can replay a light field's true gains (``depth.bench.cases.true_view_gains``)."""
    vignetting = view_vignetting(camera, n_views, shape, du, dv)
    exposure = camera.exposure * (1.0 + rng.uniform(-camera.exposure_jitter, camera.exposure_jitter))
    balance = 1.0 + rng.uniform(-camera.white_balance_jitter, camera.white_balance_jitter, 3)
    noise = rng.standard_normal(tuple(shape) + (3,))
    residue = _smooth_residue(rng, shape, camera.devignetting_residue)
    return ViewDraws(exposed_vignetting=exposure * vignetting, balance=balance, noise=noise, residue=residue)


def apply_camera(radiance: np.ndarray, camera: CameraModel, n_views: int, du: int, dv: int,
                 rng: np.random.Generator) -> np.ndarray:
    """One view's radiance (H, W, 3, linear) -> the camera's 8-bit view, float values k/255.

    Vignetting of the view, exposure and white-balance jitter, Poisson-Gaussian noise,
    saturation, optional devignetting (with residue, after the noise) and quantisation.
    ``rng`` supplies this view's random numbers (the caller seeds it per light field).
    """
    radiance = np.asarray(radiance, dtype=np.float64)
    shape = radiance.shape[:2]
    draws = draw_view(camera, n_views, shape, du, dv, rng)
    signal = np.clip(radiance * draws.exposed_vignetting[..., None] * draws.balance, 0.0, 1.0)
    sigma = np.sqrt(camera.noise_gain * signal + camera.noise_floor ** 2)
    noisy = np.clip(signal + sigma * draws.noise, 0.0, 1.0)  # saturates at full scale
    if camera.devignetted:
        vignetting = view_vignetting(camera, n_views, shape, du, dv)
        noisy = np.clip(noisy / (vignetting * draws.residue)[..., None], 0.0, 1.0)
    return np.round(noisy * 255.0) / 255.0


def render_through_lenslets(radiance_views: np.ndarray, truth: np.ndarray, camera: CameraModel,
                            seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render source views through the raw lenslet synthesiser and decode them.

    ``radiance_views`` (U, V, H, W, 3) in [0, 1] must cover the lenslet disc (13x13 views for
    the defaults; outer views are clamped otherwise); ``truth`` (H, W) the centre view's
    disparity in px.  Returns the decoded views (9x9 or what the decoder keeps), their
    validity weights and the truth resampled onto the decoded pixel grid (one row per lenslet
    row, square pixels: the same pixel scale as the source, so disparities keep their size).
    """
    from scipy import ndimage

    from depth.lightfield.decode import decode_lenslet
    from depth.synthetic.lenslet import SynthCamera, synthesise_raw

    _, _, h, w, _ = radiance_views.shape
    pitch = 10.38
    row_spacing = pitch * math.sqrt(3) / 2  # one source row per lenslet row, 2/sqrt(3) source px per lenslet
    raw_cam = SynthCamera(height=int(round(h * row_spacing)) + 8, width=int(round(w * row_spacing)) + 8,
                          noise=camera.lenslet_noise, seed=seed)
    synthetic = synthesise_raw(np.clip(radiance_views * camera.exposure, 0.0, 1.0), raw_cam)
    lf = decode_lenslet(synthetic.raw, synthetic.white, bayer=raw_cam.bayer, black=raw_cam.black,
                        white_level=raw_cam.white_level, grid=synthetic.grid)
    meta = lf.metadata["decode"]
    hd, wd = lf.views.shape[2:4]
    yc, xc = synthetic.source_centre
    yy, xx = np.mgrid[0:hd, 0:wd].astype(np.float64)
    sy = yc + meta["lenslet_row0"] + yy
    sx = xc + meta["row_coord0"] / meta["row_ratio"] + xx
    inside = (sy >= 0) & (sy <= h - 1) & (sx >= 0) & (sx <= w - 1)
    rows = np.flatnonzero(inside.all(axis=1))
    cols = np.flatnonzero(inside.all(axis=0))
    if rows.size < 16 or cols.size < 16:
        raise ValueError(f"render_through_lenslets: decoded views cover only {rows.size}x{cols.size} source px")
    crop = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    gt = ndimage.map_coordinates(np.asarray(truth, np.float64), [sy[crop], sx[crop]], order=1)
    views = np.round(np.clip(lf.views[:, :, crop[0], crop[1]], 0.0, 1.0) * 255.0) / 255.0
    return views.astype(np.float32), lf.validity[:, :, crop[0], crop[1]], gt.astype(np.float32)
