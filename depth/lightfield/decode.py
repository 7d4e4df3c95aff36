"""Raw lenslet image -> sub-aperture views (Sec. 3.3 of Ko et al. 2018, after Dansereau et al. 2013).

Stages, in order (:func:`decode_lenslet`):

1. **Levels**: ``(raw - black) / (white_level - black)`` for the picture and the white image.
2. **Devignetting**: the picture divided by the white image, pixel by pixel on the Bayer mosaic
   (this also white-balances: the white image saw a white diffuser through the same filters).
   Pixels where the white image is below ``white_floor`` of its phase's bright level (the gaps
   between lenslet images) are set to 0 and count as invalid.
3. **Demosaicing**, lenslet-aware by default (``demosaic="lenslet"``): bilinear normalised
   convolution that averages, for each colour, only the 3x3 neighbours on the *same* lenslet
   image that are lit; OpenCV's ``cv2.cvtColor`` Bayer -> RGB (``"EA"`` edge-aware,
   ``"bilinear"``) is the alternative.  Measured on the synthesiser (plane of disparity 0.3 px,
   13x13-view source): the decoded 9x9 light field's EPI slopes are 0.293 / 0.292 px
   (horizontal / vertical) with the lenslet-aware demosaic and 0.270 / 0.256 px with OpenCV's EA,
   whose 3x3 footprint pulls in, near the rim of each lenslet image, the neighbouring lenslet (a
   different spatial point seen from the opposite side of the aperture) and the dark gap; inner
   7x7: 0.299 / 0.296 against 0.295 / 0.289.  Hence the default; both cost about the same
   (:mod:`depth.bench.decode`).  Both live in :mod:`depth.lightfield.demosaic`.
4. **Alignment and slicing, one resampling**: for lenslet (i, j) of the fitted
   :class:`~depth.lightfield.lenslet_grid.LensletGrid` and angular offsets (s, t) in ``-N..N``, the sample
   at ``centre(i, j) + s * step * n + t * step * r`` (``r`` along the rows, ``n`` their downward
   normal, ``step = pitch / ceil(pitch - 0.05)`` px, see
   :func:`~depth.lightfield.lenslet_grid.default_angular_step`) is interpolated bilinearly from the four
   neighbouring pixels *of the same lenslet* (weights renormalised; float64 coordinates).  This
   is the rotate + scale + translate warp that puts every lenslet centre on a pixel centre, done
   lenslet by lenslet, so the hexagonal rows' half-pitch shift costs no extra interpolation and
   the angular sampling stays isotropic (a separate x/y scale would make the views' disparity
   differ between u and v by the hex ratio's rounding).  A plain ``cv2.remap`` here mixes
   lenslets at the rim (the 9x9 corner views' displacement error was 0.75 px instead of 0.23 px
   on the synthesiser) and rounds coordinates to 1/32 px.
5. **Hex to rectangular**: along each lenslet row, samples at ``x_row = j + (i mod 2)/2``
   pitches are resampled (cubic, ``cv2.remap``) onto columns ``x_start + k * rho`` with
   ``rho = row_spacing / pitch`` (sqrt(3)/2 for a regular array): square output pixels,
   2/sqrt(3) more columns than lenslets per row.
6. **Trimming**: the odd square of views is grown from the centre while the middle views of
   its edges keep a mean weight (stage 7's, before the disc) of at least ``min_view_weight`` of
   the centre view's, dropping the dark rim of the lenslet disc; ``n_views`` forces the size.
   The corners of the kept square fall outside the round lenslet image: their low weight is in
   the validity map.
7. **Validity**: the white image sampled like the picture, relative to its bright level, in
   [0, 1]; 0 where it was below ``white_floor``; times the demosaic's completeness (the share
   of its kernel found on the lenslet: below 1 at the rim, where the colour is biased towards
   the centre) and the share of the bilinear footprint on the lenslet; times a soft disc of
   radius pitch/2 in the angular plane, because samples farther from the centre than half a
   pitch (the corners of the square of views) may lie on a neighbouring lenslet's image.

The output's disparity convention is the project's (:mod:`depth.lightfield.model`); the metadata's
``decode`` entry records the grid, the angular step and where output pixel (0, 0) lies
(``lenslet_row0``, ``row_coord0`` pitches, ``row_ratio``), which ties views to lenslets.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from depth.lightfield.demosaic import BAYER_CODES, demosaic_lenslet, demosaic_opencv
from depth.lightfield.lenslet_grid import LensletGrid, default_angular_step, grey_white, lenslet_grid_for
from depth.lightfield.model import LightField, LightFieldError
from depth.lightfield.strips import run_strips

__all__ = ["DecodeOptions", "DecodeError", "decode_lenslet"]



class DecodeError(LightFieldError):
    """Raw and white images that cannot be decoded together (the message says why)."""


@dataclass(frozen=True)
class DecodeOptions:
    """Decoder settings (see the module docstring for what each stage does).

    Attributes
    ----------
    n_views
        Odd number of views kept per axis; ``None`` trims automatically.
    min_view_weight
        Automatic trimming keeps the square whose edge-middle views have a mean weight of at
        least this share of the centre view's (stage 6).
    white_floor
        White-image values below this share of their Bayer phase's bright level are gaps.
    angular_step_px
        Sensor distance between neighbouring views (px); default :func:`depth.lightfield.lenslet_grid.default_angular_step`.
    demosaic
        ``"lenslet"`` (lenslet-aware bilinear, the default), ``"EA"`` (OpenCV edge-aware) or
        ``"bilinear"`` (OpenCV); see stage 3.
    strip_rows
        Lenslet rows sliced at once (bounds the memory of the gathers; 4 keeps them in the caches:
        about 20 % less CPU than 24 on the 3280² benchmark raw, the same output).
    max_gap_brightness
        Refuse a white image when the picture's mean brightness in the white image's gaps
        exceeds this share of its brightness at the lit centres (a white image of another
        camera); ``None`` skips the check.
    """

    n_views: int | None = None
    min_view_weight: float = 0.7
    white_floor: float = 0.05
    angular_step_px: float | None = None
    demosaic: str = "lenslet"
    strip_rows: int = 4
    max_gap_brightness: float | None = 0.5

    def check(self) -> None:
        if self.n_views is not None and (self.n_views < 3 or self.n_views % 2 == 0):
            raise DecodeError(f"n_views must be an odd number >= 3, got {self.n_views}")
        if not 0.0 < self.min_view_weight <= 1.0:
            raise DecodeError(f"min_view_weight must be in (0, 1], got {self.min_view_weight}")
        if not 0.0 < self.white_floor < 1.0:
            raise DecodeError(f"white_floor must be in (0, 1), got {self.white_floor}")
        if self.angular_step_px is not None and not 0.2 <= self.angular_step_px <= 5.0:
            raise DecodeError(f"angular_step_px must be in [0.2, 5] px, got {self.angular_step_px}")
        if self.demosaic not in ("lenslet", "EA", "bilinear"):
            raise DecodeError(f"demosaic must be 'lenslet', 'EA' or 'bilinear', got {self.demosaic!r}")
        if self.strip_rows < 1:
            raise DecodeError(f"strip_rows must be positive, got {self.strip_rows}")


def _normalise(image: np.ndarray, black: float, white_level: float) -> np.ndarray:
    """``(image - black) / (white_level - black)`` clipped at 0, float32: one copy, then in place
    (the same float32 operations as the expression, without its two temporaries)."""
    out = np.array(image, np.float32)
    out -= np.float32(black)
    out /= np.float32(white_level - black)
    return np.clip(out, 0.0, None, out=out)


def _gap_brightness(raw_n: np.ndarray, white_n: np.ndarray) -> float:
    """Mean picture brightness in the white image's gaps over that in its lit lenslet centres.

    The picture was taken through the same lenslets, so its gaps are dark too: 0.015 on the
    synthesiser, against 0.86-0.94 for a white image of a camera whose grid is shifted by a few
    pixels or has another pitch.  (Sampled on every 4th row and column.)"""
    r, w = raw_n[::4, ::4], white_n[::4, ::4]
    level = float(np.percentile(w, 99.0))
    gap, lit = w < 0.05 * level, w > 0.5 * level
    if not gap.any() or not lit.any():
        return 0.0
    lit_mean = float(r[lit].mean())
    return float(r[gap].mean()) / lit_mean if lit_mean > 0 else 0.0


def _devignette(raw_n: np.ndarray, white_n: np.ndarray, floor: float) -> tuple[np.ndarray, float]:
    """Picture / white per Bayer phase; gaps (white below ``floor`` of the phase level) -> 0."""
    ratio = np.zeros_like(raw_n)

    def phase(index: int) -> None:
        dy, dx = divmod(index, 2)
        w = white_n[dy::2, dx::2]
        level = max(float(np.percentile(w, 99.0)), 1e-6)
        ok = w >= floor * level
        r = ratio[dy::2, dx::2]
        np.divide(raw_n[dy::2, dx::2], w, out=r, where=ok)

    run_strips(phase, range(4))  # the four Bayer phases write disjoint pixels
    clipped = float(np.mean(ratio > 1.0))
    np.clip(ratio, 0.0, 1.0, out=ratio)
    return ratio, clipped


def _lenslet_ranges(grid: LensletGrid, margin: float) -> tuple[int, int, int, int]:
    """Rows i_lo..i_hi and columns j_lo..j_hi of lenslets whose centres lie ``margin`` px inside."""
    h, w = grid.image_shape
    n_i = int(h / grid.row_spacing_px) + 4
    n_j = int(w / grid.pitch_px) + 4
    ii, jj = np.meshgrid(np.arange(-n_i, n_i + 1), np.arange(-n_j, n_j + 1), indexing="ij")
    x, y = grid.centres(ii, jj)
    inside = (x >= margin) & (x <= w - 1 - margin) & (y >= margin) & (y <= h - 1 - margin)
    counts = inside.sum(axis=1)
    if counts.max() < 4:
        raise DecodeError(f"fewer than 4 complete lenslets per row fit in the {w}x{h} image")
    rows = np.nonzero(counts >= 0.95 * counts.max())[0]
    j_lo = max(int(jj[r][inside[r]].min()) for r in rows)
    j_hi = min(int(jj[r][inside[r]].max()) for r in rows)
    rows = [r for r in rows if inside[r, j_lo + n_j] and inside[r, j_hi + n_j]]
    i_lo, i_hi = int(ii[rows[0], 0]), int(ii[rows[-1], 0])
    if i_hi - i_lo < 3 or j_hi - j_lo < 3:
        raise DecodeError(f"the lenslet grid leaves only {i_hi - i_lo + 1}x{j_hi - j_lo + 1} complete lenslets")
    return i_lo, i_hi, j_lo, j_hi


def _sample_maps(grid: LensletGrid, rows: np.ndarray, cols: np.ndarray, offsets: np.ndarray,
                 step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sensor (x, y) of the samples (len(rows) * len(cols), n_ang**2) and each lenslet's label."""
    pitch = grid.pitch_px
    rx, ry = grid.step_col_xy[0] / pitch, grid.step_col_xy[1] / pitch
    nx, ny = -ry, rx
    ii, jj = np.meshgrid(rows, cols, indexing="ij")
    cx, cy = grid.centres(ii.ravel(), jj.ravel())
    ss, tt = np.meshgrid(offsets, offsets, indexing="ij")
    ss, tt = ss.ravel() * step, tt.ravel() * step
    map_x = cx[:, None] + ss[None, :] * nx + tt[None, :] * rx
    map_y = cy[:, None] + ss[None, :] * ny + tt[None, :] * ry
    labels = ((ii.ravel() + 4096) * 8192 + (jj.ravel() + 4096)).astype(np.int32)
    return map_x, map_y, labels


def _gather_own_lenslet(planes: np.ndarray, usable_labels: np.ndarray, map_x: np.ndarray, map_y: np.ndarray,
                        own: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of ``planes`` (C, H, W) at (map_x, map_y) from the sample's own lenslet only.

    ``usable_labels`` holds each pixel's lenslet label, or -1 where the pixel is not usable.  The
    four neighbours are weighted bilinearly (float64 coordinates, exact) and kept only when
    their label is the sample's ``own``; the weights are then renormalised.  Returns the samples
    (C, ...) and the kept share of the bilinear weight (1 deep inside a lenslet image, less
    where the footprint leaves it, 0 outside).  Channel planes (not pixels of C values) keep
    every step a contiguous 1-D gather or product."""
    h, w = usable_labels.shape
    x0 = np.clip(np.floor(map_x).astype(np.int64), 0, w - 2)
    y0 = np.clip(np.floor(map_y).astype(np.int64), 0, h - 2)
    fx = np.clip(map_x - x0, 0.0, 1.0).astype(np.float32)
    fy = np.clip(map_y - y0, 0.0, 1.0).astype(np.float32)
    base = y0 * w + x0
    del x0, y0
    flat_lab = usable_labels.ravel()
    flat = planes.reshape(planes.shape[0], h * w)
    gx, gy = 1.0 - fx, 1.0 - fy
    acc = np.zeros((planes.shape[0],) + map_x.shape, np.float32)
    total = np.zeros(map_x.shape, np.float32)
    own = own[:, None]
    for dy in (0, 1):
        for dx in (0, 1):
            idx = base + (dy * w + dx)
            weight = (fx if dx else gx) * (fy if dy else gy)
            weight *= np.take(flat_lab, idx) == own
            total += weight
            for c in range(flat.shape[0]):
                values = np.take(flat[c], idx)
                acc[c] += np.multiply(weight, values, out=values)
    inv = np.maximum(total, 1e-12)
    for c in range(flat.shape[0]):
        acc[c] /= inv
    return acc, total


def _choose_views(weights: np.ndarray, options: DecodeOptions) -> int:
    """Odd number of central views kept per axis (stage 6) from mean weights (n_ang, n_ang)."""
    n_ang = weights.shape[0]
    if options.n_views is not None:
        if options.n_views > n_ang:
            raise DecodeError(f"n_views={options.n_views} exceeds the {n_ang} views a lenslet holds")
        return options.n_views
    c = n_ang // 2
    ref = weights[c, c]
    keep = 1
    for half in range(1, c + 1):
        edge = min(weights[c - half, c], weights[c + half, c], weights[c, c - half], weights[c, c + half])
        if edge < options.min_view_weight * ref:
            break
        keep = 2 * half + 1
    if keep < 3:
        raise DecodeError("fewer than 3x3 views are lit in the white image (wrong white image or grid?)")
    return keep


def decode_lenslet(raw: np.ndarray, white: np.ndarray, bayer: str = "BGGR", black: float = 0.0,
                   white_level: float | None = None, grid: LensletGrid | None = None,
                   options: DecodeOptions = DecodeOptions(), pitch_hint: float | None = None,
                   cache_dir: Any = None, metadata: dict[str, Any] | None = None,
                   progress: bool = False) -> LightField:
    """Decode a raw lenslet image into a :class:`LightField` (stages in the module docstring).

    Parameters
    ----------
    raw, white
        Raw picture and white image, (H, W) Bayer counts (any numeric type), same size.
    bayer
        Sensor pattern, one of :data:`depth.lightfield.demosaic.BAYER_CODES` (``"BGGR"`` on a first-generation Lytro).
    black, white_level
        Sensor levels in counts; ``white_level`` defaults to the dtype's maximum for integers, 1.0
        for floats.
    grid
        Lenslet grid; fitted to ``white`` (and cached) when omitted.
    options
        :class:`DecodeOptions`.
    pitch_hint, cache_dir
        Passed to :func:`depth.lightfield.lenslet_grid.lenslet_grid_for`.
    metadata
        Extra metadata for the light field.
    progress
        Show a tqdm bar on stderr.

    Raises
    ------
    DecodeError
        Shapes that differ, an unknown Bayer pattern, bad levels or options, a grid that does
        not fit the image.
    """
    import cv2

    options.check()
    raw = np.asarray(raw)
    white = np.asarray(white)
    if raw.ndim != 2 or white.ndim != 2:
        raise DecodeError(f"raw and white images must be 2-D Bayer mosaics, got {raw.shape} and {white.shape}")
    if raw.shape != white.shape:
        raise DecodeError(f"raw image is {raw.shape[1]}x{raw.shape[0]} but the white image is "
                          f"{white.shape[1]}x{white.shape[0]}: a white image of another camera?")
    if bayer not in BAYER_CODES:
        raise DecodeError(f"bayer must be one of {sorted(BAYER_CODES)}, got {bayer!r}")
    if white_level is None:
        white_level = float(np.iinfo(raw.dtype).max) if np.issubdtype(raw.dtype, np.integer) else 1.0
    if not white_level > black:
        raise DecodeError(f"white_level ({white_level}) must exceed black ({black})")
    if grid is None:
        grid = lenslet_grid_for(white, pitch_hint=pitch_hint, cache_dir=cache_dir)
    elif tuple(grid.image_shape) != raw.shape:
        raise DecodeError(f"lenslet grid was fitted to a {grid.image_shape} image, the raw is {raw.shape}")
    pitch = grid.pitch_px
    step = options.angular_step_px or default_angular_step(pitch)
    half = int(math.floor(0.5 * pitch / step + 1e-6))
    offsets = np.arange(-half, half + 1, dtype=np.float64)
    n_ang = offsets.size

    raw_n = _normalise(raw, black, white_level)
    white_n = _normalise(white, black, white_level)
    gap_ratio = _gap_brightness(raw_n, white_n)
    if options.max_gap_brightness is not None and gap_ratio > options.max_gap_brightness:
        raise DecodeError(
            f"the picture is bright where the white image has gaps between lenslets ({100 * gap_ratio:.0f} % of "
            f"the lit level, limit {100 * options.max_gap_brightness:.0f} %): the white image's lenslet grid does "
            f"not match the picture's, a white image of another camera?")
    ratio, clipped = _devignette(raw_n, white_n, options.white_floor)
    del raw_n
    weight_image = np.clip(grey_white(white_n), 0.0, 1.0)
    weight_image[weight_image < options.white_floor] = 0.0
    del white_n

    i_lo, i_hi, j_lo, j_hi = _lenslet_ranges(grid, margin=half * step + 2.0)
    rows = np.arange(i_lo, i_hi + 1)
    cols = np.arange(j_lo, j_hi + 1)
    labels = grid.labels()
    # colour and white weight side by side: one gather fetches all four per neighbour
    rgbw = np.empty((4,) + ratio.shape, np.float32)  # R, G, B and white-weight planes
    if options.demosaic == "lenslet":
        weight_image *= demosaic_lenslet(ratio, weight_image > 0, labels, bayer, out=rgbw[:3])
    else:
        rgbw[:3] = np.moveaxis(demosaic_opencv(ratio, bayer, options.demosaic), -1, 0)
    rgbw[3] = weight_image
    usable_labels = np.where(weight_image > 0, labels, -1).astype(np.int32)
    del labels, ratio, weight_image
    # mean weight per view from every 4th lenslet row, to choose the kept views first
    white_plane = rgbw[3:]
    sparse_rows = rows[::4]
    pieces: dict[int, np.ndarray] = {}

    def white_strip(s0: int) -> None:
        mx, my, own = _sample_maps(grid, sparse_rows[s0:s0 + options.strip_rows], cols, offsets, step)
        white_s, share = _gather_own_lenslet(white_plane, usable_labels, mx, my, own)
        pieces[s0] = white_s[0] * share

    run_strips(white_strip, range(0, sparse_rows.size, options.strip_rows))
    del white_plane
    mean_w = np.concatenate([pieces[k] for k in sorted(pieces)]).mean(axis=0).reshape(n_ang, n_ang)
    del pieces
    keep = _choose_views(mean_w, options)
    first = (n_ang - keep) // 2
    kept = offsets[first:first + keep]

    n_i, n_j = rows.size, cols.size
    hex_views = np.empty((keep, keep, n_i, n_j, 3), np.float32)
    hex_weight = np.empty((keep, keep, n_i, n_j), np.float32)
    starts = range(0, n_i, options.strip_rows)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(starts), desc="decode: slicing lenslets", unit="strip", leave=False)

    def slice_strip(s0: int) -> None:
        chunk = rows[s0:s0 + options.strip_rows]
        mx, my, own = _sample_maps(grid, chunk, cols, kept, step)
        samples, share = _gather_own_lenslet(rgbw, usable_labels, mx, my, own)
        rgb_s = samples[:3].reshape(3, chunk.size, n_j, keep, keep)
        hex_views[:, :, s0:s0 + chunk.size] = rgb_s.transpose(3, 4, 1, 2, 0)
        weights = (samples[3] * share).reshape(chunk.size, n_j, keep, keep)
        hex_weight[:, :, s0:s0 + chunk.size] = weights.transpose(2, 3, 0, 1)
        if bar is not None:
            bar.update(1)

    run_strips(slice_strip, starts)  # strips write disjoint rows: same result on any number of threads
    if bar is not None:
        bar.close()
    del usable_labels, rgbw

    # stage 5: hex rows -> rectangular columns of square pixels
    rho = grid.row_spacing_px / pitch
    x_start = 0.5  # row coordinate (pitches, relative to column j_lo) of output column 0
    n_q = int(math.floor((n_j - 1 - x_start) / rho)) + 1
    x_out = x_start + rho * np.arange(n_q)
    parity = np.mod(rows, 2).astype(np.float64)
    map_x = (x_out[None, :] - parity[:, None] / 2.0).astype(np.float32)
    map_y = np.repeat(np.arange(n_i, dtype=np.float32)[:, None], n_q, axis=1)
    views = np.empty((keep, keep, n_i, n_q, 3), np.float32)
    validity = np.empty((keep, keep, n_i, n_q), np.float32)
    ss, tt = np.meshgrid(kept, kept, indexing="ij")
    disc = np.clip(0.5 * pitch - step * np.hypot(ss, tt) + 0.5, 0.0, 1.0).astype(np.float32)

    def resample_row(u: int) -> None:
        # one row of views per task, clipped while its planes are in the cache (the views are
        # in [0, 1] after this: LightField's check then neither clips nor copies them again)
        for v in range(keep):
            view, valid = views[u, v], validity[u, v]
            cv2.remap(hex_views[u, v], map_x, map_y, cv2.INTER_CUBIC, dst=view, borderMode=cv2.BORDER_REPLICATE)
            cv2.remap(hex_weight[u, v], map_x, map_y, cv2.INTER_LINEAR, dst=valid, borderMode=cv2.BORDER_REPLICATE)
            valid *= disc[u, v]
            np.clip(view, 0.0, 1.0, out=view)
            np.clip(valid, 0.0, 1.0, out=valid)

    run_strips(resample_row, range(keep))  # rows of views are disjoint: the same bits on any thread count
    del hex_views, hex_weight
    meta = dict(metadata or {})
    meta["decode"] = {
        "grid": grid.to_json(), "pitch_px": pitch, "rotation_rad": grid.rotation_rad,
        "row_spacing_px": grid.row_spacing_px, "angular_step_px": step, "views_per_lenslet": n_ang,
        "lenslet_row0": int(i_lo), "lenslet_col0": int(j_lo),
        "first_row_shifted": bool(LensletGrid.row_is_shifted(i_lo)), "row_coord0": float(j_lo + x_start),
        "row_ratio": float(rho), "bayer": bayer, "black": float(black), "white_level": float(white_level),
        "clipped_fraction": clipped, "gap_brightness": gap_ratio, "options": asdict(options),
        "mean_view_weight": mean_w[first:first + keep, first:first + keep].round(4).tolist(),
    }
    try:
        return LightField(views=views, metadata=meta, validity=validity)
    except LightFieldError as exc:
        raise DecodeError(f"decoded light field is not usable: {exc}") from exc
