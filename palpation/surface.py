"""The touchable surface: a heightfield made C2-continuous and band-limited, sampled per tick.

A :class:`Surface` is built once per heightfield (and placement) and then evaluated at the
servo rate.  Everything derived from the grid is computed in the constructor and cached on
the object; a tick only reads a 4x4 block of precomputed coefficients.

Interpolation
-------------
Heights are interpolated with an *interpolating cubic B-spline* (``scipy.ndimage``
prefilter, mirror boundary): the surface passes through the grid values and is C2, so
height, gradient and the normal are continuous across cell borders -- no force step when the
stylus crosses a cell (C1 is what the contact force needs; C2 keeps its rate of change
continuous too).  Outside the grid the query point is clamped to the border cell.

Noise rejection and the tip
---------------------------
Depth estimates carry error; rendered as geometry it becomes force the skin does not have.
The surface that is touched is therefore (:func:`touchable_heights`):

1. **denoised** (:mod:`palpation.denoise`), ``denoise="wiener"`` (the default): driven by the
   heightfield's own per-cell uncertainty ``z_std_m`` when the file holds it (a cell that
   says it is clean keeps its height), otherwise by a spectral estimate of the error that
   handles correlated error, not only white -- both through the locally adaptive
   (sliding-window DCT, :mod:`palpation.local_wiener`) Wiener filter with patches of about
   3 mm of skin; ``"spectral"`` ignores ``z_std_m``, ``"global"`` is the one-spectrum Wiener
   filter of the previous version, ``"white"`` the white-noise (Immerkær) Wiener filter of
   earlier ones, ``"none"`` skips it;
2. **touched by a spherical tip** of radius ``tip_radius_m`` (:mod:`palpation.tip`): the
   surface the tip's lowest point rides on, the morphological dilation of the heightfield by
   the sphere.  It replaces the Gaussian "band-limit" of earlier versions, which flattened
   texture a tip of that size would feel;
3. **band-limited in skin units** (:func:`skin_lowpass`): flat up to ``passband_cyc_per_mm``
   (default 5 cycles/mm, the top of the metrics' texture band) and zero above 1.5 times that
   (raised cosine between).  Without it the interpolating spline renders images of the
   grid's finest detail (and the tip's kinks) above the grid's Nyquist frequency -- at 10 mm/s
   over a 40 µm grid 14 mN of lateral force at 150-180 Hz on a *clean* surface.  Unlike a
   Gaussian it leaves the texture band untouched, and the buzz band (above 1.5 x the texture
   top at the stroke's speed, or 150 Hz) receives nothing from the geometry.

Height gradients are then exact derivatives of the spline of that surface, so the normals the
contact model uses come from the band-limited surface (force shading in the sense of
Morgenbesser & Srinivasan 1996: smoothly varying normals instead of the sampled facets).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from palpation.denoise import denoise_wiener, denoise_with_std, estimate_noise_spectrum, estimate_noise_std
from palpation.local_wiener import DEFAULT_PILOT, PILOTS, patch_cells
from palpation.params import non_negative, positive
from palpation.tip import tip_surface

if TYPE_CHECKING:
    from palpation.local_wiener import ProgressBar

__all__ = ["Surface", "SurfaceParams", "estimate_noise_std", "estimate_noise_spectrum", "denoise_wiener",
           "touchable_heights", "bandlimited_heights", "skin_lowpass", "upsample_factor", "surface_progress",
           "DEFAULT_TIP_RADIUS_M", "DENOISE_METHODS"]

DENOISE_METHODS = ("wiener", "spectral", "global", "white", "none")
#: Default tip radius on the skin, metres (see ``assets/docs/force_quality.md`` for the choice).
DEFAULT_TIP_RADIUS_M = 50e-6
#: :func:`surface_progress` shows its bar once the preparation has taken this long, seconds.
PROGRESS_DELAY_S = 1.0


@dataclass(frozen=True)
class SurfaceParams:
    """How the heightfield is made touchable.

    Parameters
    ----------
    tip_radius_m : float
        Radius of the spherical tip on the skin, metres (default :data:`DEFAULT_TIP_RADIUS_M`);
        0 is a point tip.
    denoise : str
        ``"wiener"`` (default: ``z_std_m`` when the heightfield has it, else the spectral
        estimate; locally adaptive), ``"spectral"``, ``"global"``, ``"white"`` or ``"none"``
        (see the module docstring).
    passband_cyc_per_mm : float or None
        Top of the kept band on the skin, cycles/mm (default 5); nothing above 1.5 times it
        is rendered.  ``None`` disables the band limit.
    pilot : str
        First stage of the locally adaptive filter (``denoise="wiener"`` or ``"spectral"``):
        ``"threshold"`` (hard thresholding) or ``"learned"`` (a CNN's estimate of the clean skin,
        :mod:`palpation.learned_pilot`; loads torch).  Default :data:`palpation.local_wiener.DEFAULT_PILOT`.
    """

    tip_radius_m: float = DEFAULT_TIP_RADIUS_M
    denoise: str = "wiener"
    passband_cyc_per_mm: float | None = 5.0
    pilot: str = DEFAULT_PILOT

    def __post_init__(self) -> None:
        non_negative("SurfaceParams.tip_radius_m", self.tip_radius_m, "m")
        positive("SurfaceParams.passband_cyc_per_mm", self.passband_cyc_per_mm, "cycles/mm", optional=True)
        if self.denoise not in DENOISE_METHODS:
            raise ValueError(f"SurfaceParams.denoise must be one of {DENOISE_METHODS}, got {self.denoise!r}")
        if self.pilot not in PILOTS:
            raise ValueError(f"SurfaceParams.pilot must be one of {PILOTS}, got {self.pilot!r}")
        if self.pilot != DEFAULT_PILOT and self.denoise not in ("wiener", "spectral"):
            raise ValueError(f"SurfaceParams.pilot {self.pilot!r} is the first stage of the locally adaptive filter "
                             f"(denoise 'wiener' or 'spectral'); denoise {self.denoise!r} would ignore it")


def denoised_heights(z: np.ndarray, params: SurfaceParams, z_std_m: np.ndarray | None,
                     spacing_m: tuple[float, float], progress: ProgressBar | None = None) -> np.ndarray:
    """``z`` (metres) after the noise rejection ``params.denoise`` (float64, metres).

    ``spacing_m`` (dy, dx), metres: the grid's spacing, which sets the locally adaptive
    filter's patch on the skin (:func:`palpation.local_wiener.patch_cells`).  ``progress``: a
    ``tqdm`` bar the locally adaptive filter reports to (the slow part on a large fine map).
    """
    out = np.asarray(z, dtype=np.float64)
    patch = patch_cells(spacing_m)
    if params.denoise in ("wiener", "global") and z_std_m is not None:
        return denoise_with_std(out, z_std_m, patch_cells=patch if params.denoise == "wiener" else None,
                                pilot=params.pilot, progress=progress)
    if params.denoise in ("wiener", "spectral"):
        return denoise_wiener(out, patch_cells=patch, pilot=params.pilot, progress=progress)
    if params.denoise == "global":
        return denoise_wiener(out)
    if params.denoise == "white":
        return denoise_wiener(out, estimate_noise_std(out))
    return out.copy()


def touchable_heights(z: np.ndarray, spacing_m: tuple[float, float], params: SurfaceParams,
                      z_std_m: np.ndarray | None = None, progress: ProgressBar | None = None) -> np.ndarray:
    """The touchable height map (float64, metres): denoised, the tip's surface over it, band-limited.

    With a band limit the map is resampled :func:`upsample_factor` times finer over the same
    extent (``(H - 1) k + 1`` rows); :func:`palpation.scene.build_surface` infers the spacing.

    ``z_std_m``: the heightfield's per-cell 1σ uncertainty (metres) when it has one.
    ``progress``: a ``tqdm`` bar for the denoising, which takes nearly all the time on a large
    fine map (``assets/docs/reports/surface_prepare.md``).
    """
    out = tip_surface(denoised_heights(z, params, z_std_m, spacing_m, progress), spacing_m, params.tip_radius_m)
    if params.passband_cyc_per_mm is not None:
        out = skin_lowpass(out, spacing_m, params.passband_cyc_per_mm,
                           upsample_factor(spacing_m, params.passband_cyc_per_mm))
    return out


def surface_progress(shape: tuple[int, ...], spacing_m: tuple[float, float]) -> ProgressBar:
    """A ``tqdm`` bar on stderr for :func:`touchable_heights` of a map of ``shape`` cells at ``spacing_m``
    (metres); it appears only after :data:`PROGRESS_DELAY_S`, so a small map prints nothing, and only
    when stderr is a terminal (a log or a test's captured output gets no carriage-return lines)."""
    from tqdm import tqdm

    return tqdm(total=0, desc=f"touchable surface {shape[0]}x{shape[1]} cells at {spacing_m[0] * 1e6:g} µm",
                unit="step", delay=PROGRESS_DELAY_S, mininterval=1.0, leave=False, disable=None)


#: Former name of :func:`touchable_heights`.
bandlimited_heights = touchable_heights


def upsample_factor(spacing_m: tuple[float, float], passband_cyc_per_mm: float | None) -> int:
    """How much finer the touchable grid is than the heightfield's: enough that its Nyquist
    frequency is twice the band limit's stop (1.5 x ``passband_cyc_per_mm``), so the spline's
    images of the kept band fall far above anything a stroke turns into buzz."""
    if passband_cyc_per_mm is None:
        return 1
    fine_mm = 1.0 / (4.0 * 1.5 * passband_cyc_per_mm)
    return max(1, int(math.ceil(max(spacing_m) * 1e3 / fine_mm - 1e-9)))


def skin_lowpass(z: np.ndarray, spacing_m: tuple[float, float], passband_cyc_per_mm: float,
                 factor: int = 1) -> np.ndarray:
    """``z`` low-passed -- gain 1 up to ``passband_cyc_per_mm`` on the skin, 0 above 1.5 times
    it, a raised cosine between -- and resampled ``factor`` times finer (band-limited
    interpolation): ``(H - 1) factor + 1`` by ``(W - 1) factor + 1`` points over the same
    extent.  FFT of the mirrored map, so no edge artefacts.  float64, unit of ``z``."""
    z = np.asarray(z, dtype=np.float64)
    dy, dx = (float(s) * 1e3 for s in spacing_m)  # mm
    stop = 1.5 * passband_cyc_per_mm
    mean = z.mean()
    d = z - mean
    ext = np.block([[d, d[:, ::-1]], [d[::-1, :], d[::-1, ::-1]]])
    rows, cols = ext.shape
    fy = np.fft.fftfreq(rows, dy)[:, None]
    fx = np.fft.rfftfreq(cols, dx)[None, :]
    f = np.sqrt(fy * fy + fx * fx)
    t = np.clip((f - passband_cyc_per_mm) / (stop - passband_cyc_per_mm), 0.0, 1.0)
    spectrum = np.fft.rfft2(ext) * (0.5 * (1.0 + np.cos(np.pi * t)))
    if factor > 1:  # zero-pad the spectrum (Nyquist bins dropped)
        half = rows // 2
        padded = np.zeros((rows * factor, cols * factor // 2 + 1), dtype=complex)
        padded[:half, : cols // 2] = spectrum[:half, : cols // 2]
        padded[-(rows - half - 1):, : cols // 2] = spectrum[half + 1:, : cols // 2]
        spectrum = padded * (factor * factor)
    out = np.fft.irfft2(spectrum, s=(rows * factor, cols * factor))
    return out[: (z.shape[0] - 1) * factor + 1, : (z.shape[1] - 1) * factor + 1] + mean


#: largest coefficient grid (values) that :class:`Surface` also keeps as Python rows (~32 MiB)
_ROW_CACHE_MAX = 1 << 20


class Surface:
    """A C2 height function ``h(x, y)`` over a regular grid, with its gradient.

    Parameters
    ----------
    heights : (H, W) array
        Heights at the grid points, in the frame the surface is evaluated in (metres).
    spacing : (dy, dx)
        Grid spacing in that frame, metres.
    origin : (x0, y0)
        Position of grid point (0, 0), metres.

    Notes
    -----
    The spline coefficients are computed once (``scipy.ndimage.spline_filter``, order 3,
    mirror boundary) and padded by one cell on each side, so an evaluation is a 4x4 block
    times two weight vectors: a few microseconds in CPython, no allocation of large arrays.
    """

    def __init__(self, heights: np.ndarray, spacing: tuple[float, float], origin: tuple[float, float] = (0.0, 0.0)):
        heights = np.asarray(heights, dtype=np.float64)
        if heights.ndim != 2 or min(heights.shape) < 2:
            raise ValueError(f"Surface heights must be a 2-D grid of at least 2x2, got shape {heights.shape}")
        if not np.all(np.isfinite(heights)):
            raise ValueError("Surface heights contain NaN or infinite values")
        dy, dx = (float(s) for s in spacing)
        if not (dy > 0 and dx > 0):
            raise ValueError(f"Surface spacing must be positive, got {spacing!r}")
        self.heights = heights
        self.heights.setflags(write=False)
        self.spacing = (dy, dx)
        self.origin = (float(origin[0]), float(origin[1]))
        coeffs = ndimage.spline_filter(heights, order=3, mode="mirror")
        # numpy "reflect" continues the coefficients as scipy's "mirror" mode does.
        self._coeffs = np.ascontiguousarray(np.pad(coeffs, 1, mode="reflect"))
        # The same coefficients as rows of Python floats for the per-tick patch (a list slice
        # costs a fraction of a 2-D ndarray slice + tolist); only for grids up to _ROW_CACHE_MAX
        # values (about 32 bytes each), larger ones slice the array.
        self._coeff_rows = self._coeffs.tolist() if self._coeffs.size <= _ROW_CACHE_MAX else None
        self._inv_dx = 1.0 / dx
        self._inv_dy = 1.0 / dy
        self._umax = heights.shape[1] - 1.0
        self._vmax = heights.shape[0] - 1.0
        self._jmax = heights.shape[1] - 2
        self._imax = heights.shape[0] - 2
        self.min_height = float(heights.min())
        self.max_height = float(heights.max())

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (rows, columns)."""
        return self.heights.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid points, metres."""
        x0, y0 = self.origin
        return (x0, x0 + self._umax * self.spacing[1], y0, y0 + self._vmax * self.spacing[0])

    def height_gradient(self, x: float, y: float) -> tuple[float, float, float]:
        """``(h, dh/dx, dh/dy)`` at ``(x, y)`` (metres; gradients dimensionless).

        Points outside the grid are clamped to its border.
        """
        ox, oy = self.origin
        inv_dx, inv_dy = self._inv_dx, self._inv_dy
        u = (x - ox) * inv_dx
        v = (y - oy) * inv_dy
        if u < 0.0:
            u = 0.0
        elif u > self._umax:
            u = self._umax
        if v < 0.0:
            v = 0.0
        elif v > self._vmax:
            v = self._vmax
        j = int(u)
        i = int(v)
        if j > self._jmax:
            j = self._jmax
        if i > self._imax:
            i = self._imax
        tx = u - j
        ty = v - i
        # Cubic B-spline basis and its derivative on the four nodes i-1 .. i+2, in plain floats
        # (a 4x4 patch of coefficients: a few µs, where small numpy products took 10).
        sx = 1.0 - tx
        tx2 = tx * tx
        wx0, wx1, wx2, wx3 = (sx * sx * sx / 6.0, (3.0 * tx2 * tx - 6.0 * tx2 + 4.0) / 6.0,
                              (-3.0 * tx2 * tx + 3.0 * tx2 + 3.0 * tx + 1.0) / 6.0, tx2 * tx / 6.0)
        dx0, dx1, dx2, dx3 = (-0.5 * sx * sx, 1.5 * tx2 - 2.0 * tx, -1.5 * tx2 + tx + 0.5, 0.5 * tx2)
        sy = 1.0 - ty
        ty2 = ty * ty
        wy0, wy1, wy2, wy3 = (sy * sy * sy / 6.0, (3.0 * ty2 * ty - 6.0 * ty2 + 4.0) / 6.0,
                              (-3.0 * ty2 * ty + 3.0 * ty2 + 3.0 * ty + 1.0) / 6.0, ty2 * ty / 6.0)
        dy0, dy1, dy2, dy3 = (-0.5 * sy * sy, 1.5 * ty2 - 2.0 * ty, -1.5 * ty2 + ty + 0.5, 0.5 * ty2)
        rows = self._coeff_rows
        if rows is not None:
            j4 = j + 4
            a0, a1, a2, a3 = rows[i][j:j4]
            b0, b1, b2, b3 = rows[i + 1][j:j4]
            c0, c1, c2, c3 = rows[i + 2][j:j4]
            d0, d1, d2, d3 = rows[i + 3][j:j4]
        else:
            (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3), (d0, d1, d2, d3) = \
                self._coeffs[i:i + 4, j:j + 4].tolist()
        ra = wx0 * a0 + wx1 * a1 + wx2 * a2 + wx3 * a3  # along x, each of the four rows
        rb = wx0 * b0 + wx1 * b1 + wx2 * b2 + wx3 * b3
        rc = wx0 * c0 + wx1 * c1 + wx2 * c2 + wx3 * c3
        rd = wx0 * d0 + wx1 * d1 + wx2 * d2 + wx3 * d3
        h = wy0 * ra + wy1 * rb + wy2 * rc + wy3 * rd
        gy = dy0 * ra + dy1 * rb + dy2 * rc + dy3 * rd
        gx = (wy0 * (dx0 * a0 + dx1 * a1 + dx2 * a2 + dx3 * a3) + wy1 * (dx0 * b0 + dx1 * b1 + dx2 * b2 + dx3 * b3)
              + wy2 * (dx0 * c0 + dx1 * c1 + dx2 * c2 + dx3 * c3) + wy3 * (dx0 * d0 + dx1 * d1 + dx2 * d2 + dx3 * d3))
        return h, gx * inv_dx, gy * inv_dy

    def height(self, x: float, y: float) -> float:
        """Height at ``(x, y)``, metres."""
        return self.height_gradient(x, y)[0]

    def sample(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised ``(h, dh/dx, dh/dy)`` at many points (for plots and metrics, not per tick)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        u = np.clip((x - self.origin[0]) * self._inv_dx, 0.0, self._umax)
        v = np.clip((y - self.origin[1]) * self._inv_dy, 0.0, self._vmax)
        # map_coordinates on the unpadded coefficients, prefiltered already.
        coeffs = self._coeffs[1:-1, 1:-1]
        coords = np.stack([v.ravel(), u.ravel()])
        h = ndimage.map_coordinates(coeffs, coords, order=3, mode="mirror", prefilter=False)
        # Derivatives by central differences of the spline at a small step (exact to O(e^2)).
        e = 1e-3
        hu = (ndimage.map_coordinates(coeffs, coords + [[0.0], [e]], order=3, mode="mirror", prefilter=False)
              - ndimage.map_coordinates(coeffs, coords - [[0.0], [e]], order=3, mode="mirror", prefilter=False)) / (2 * e)
        hv = (ndimage.map_coordinates(coeffs, coords + [[e], [0.0]], order=3, mode="mirror", prefilter=False)
              - ndimage.map_coordinates(coeffs, coords - [[e], [0.0]], order=3, mode="mirror", prefilter=False)) / (2 * e)
        shape = x.shape
        return (h.reshape(shape), (hu * self._inv_dx).reshape(shape), (hv * self._inv_dy).reshape(shape))
