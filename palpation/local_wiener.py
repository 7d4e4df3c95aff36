"""A locally adaptive Wiener filter for correlated error: sliding-window DCT, two stages.

The global Wiener filter of :mod:`palpation.denoise` takes one signal spectrum for the whole
map, but skin is not stationary: a furrow crosses one part of the patch, a wrinkle another, and
flat skin lies between.  Estimated over the whole map, the signal power is too low where the
texture is and too high where it is not, so the texture is smoothed and the flat parts keep
their error.  Here the signal power is estimated *per patch* (about 3 mm of skin), in the
patch's 2-D DCT, in two stages (the scheme of the second step of BM3D, Dabov et al. 2007,
without the block matching; Yu & Sapiro 2011 for sliding-window DCT denoising):

1. a pilot estimate: each coefficient kept if it exceeds :data:`HARD_THRESHOLD` times the
   noise's standard deviation in that coefficient, else zeroed;
2. the empirical Wiener filter: each coefficient of the noisy patch scaled by
   ``B^2 / (B^2 + V)``, ``B`` the pilot's coefficient and ``V`` the noise variance there.

Overlapping patches (stride :func:`patch_stride`) are averaged with weights ``1 / sum(gain^2)``
(patches that keep less noise count more).  The noise variance per coefficient follows from the
error's model, :class:`palpation.denoise.NoiseSpectrum`: white noise through a Gaussian of ``l``
cells has the autocorrelation ``sigma^2 exp(-d^2 / 4 l^2)`` (separable), so the variance of DCT
coefficient ``(k, m)`` is ``sigma^2 (c_k' R c_k)(c_m' R c_m)`` with ``c_k`` the DCT basis vector.
Correlated error, whose power lies in the patch's low coefficients, is told from texture by how
much it stands out *there*, not by the map's average.

The first stage can be replaced (``pilot=``, :data:`PILOTS`): ``"learned"`` takes the estimate of
a small CNN trained on the project's generated skin (:mod:`palpation.learned_pilot`), a prior on
skin that the thresholding of one noisy patch does not have; the second stage is the same.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["denoise_local", "threshold_pilot", "PILOTS", "DEFAULT_PILOT", "dct_basis", "patch_cells", "patch_stride",
           "coefficient_variance", "pass_steps", "announce_steps", "PATCH_MM", "HARD_THRESHOLD"]

#: Side of a patch on the skin, mm.  Chosen on the tuning surfaces only (``force_choices.md``:
#: 1-4 mm at 30, 80 and 100 µm grids, 25 µm correlated error; and white / correlated error at
#: 10 and 25 µm): 3 mm.  The former 2 mm was clamped to 64 cells (1.9 mm) on a 30 µm grid,
#: where the error's slope power lies at 2.5-5 cycles/mm over a regular mesh of furrows whose
#: harmonics a longer window resolves (``force_bound.md``); at 80-100 µm 2 and 3 mm are level.
PATCH_MM = 3.0
#: Smallest and largest patch side, cells (128: 3.8 mm at 30 µm; the cost grows about linearly).
PATCH_CELLS_RANGE = (8, 128)
#: Pilot stage: coefficients below this many noise standard deviations are zeroed.
HARD_THRESHOLD = 2.7
#: Patch rows processed at once (bounds the memory: rows x columns x side^2 values).
_CHUNK_ROWS = 8
#: Largest patch side (cells) transformed by matrix products; larger ones go through pocketfft
#: (``scipy.fft.dctn``, one thread).  Above about 64 cells OpenBLAS runs each small product
#: multithreaded and a 100-cell patch costs 20x the CPU of pocketfft (measured on the 2-core
#: machine; ``force_bound.md`` gives the load-time cost on the bundled sample).
_MATMUL_MAX_CELLS = 64


def patch_cells(spacing_m: tuple[float, float] | float) -> int:
    """Patch side (cells, even) for a grid of ``spacing_m`` (metres): :data:`PATCH_MM` of skin,
    clamped to :data:`PATCH_CELLS_RANGE`."""
    spacing = float(min(spacing_m)) if isinstance(spacing_m, (tuple, list)) else float(spacing_m)
    n = int(round(PATCH_MM * 1e-3 / spacing / 2.0)) * 2
    return max(PATCH_CELLS_RANGE[0], min(PATCH_CELLS_RANGE[1], n))


def patch_stride(n: int) -> int:
    """Stride between patches (cells): an eighth of the side, at least 2."""
    return max(2, n // 8)


def pass_steps(shape: tuple[int, int], n: int) -> int:
    """Progress steps of one sliding-window pass over a map of ``shape`` with patches of side
    ``n`` (cells): its chunks of :data:`_CHUNK_ROWS` patch rows, each one ``progress.update(1)``
    of :func:`denoise_local`.  0 where the map is too small to be filtered."""
    n = int(min(n, min(shape)))
    if n < 4:
        return 0
    rows = (int(shape[0]) + n) // patch_stride(n) + 1  # patch rows over the map padded by n a side
    return -(-rows // _CHUNK_ROWS)


class ProgressBar(Protocol):
    """What the denoisers need of a progress bar (a ``tqdm`` bar): a ``total`` and ``update(n)``."""

    total: int | float | None

    def update(self, n: int = 1) -> object: ...


def announce_steps(progress: ProgressBar | None, steps: int) -> None:
    """Add ``steps`` to the total of ``progress`` (a ``tqdm`` bar, or ``None``: nothing); the bar
    shows it at its next update (no redraw here, so a bar with a ``delay`` stays hidden until then)."""
    if progress is not None and steps:
        progress.total = (progress.total or 0) + int(steps)


def dct_basis(n: int) -> np.ndarray:
    """The orthonormal DCT-II matrix ``D`` (n x n): ``D @ x`` is ``scipy.fft.dct(x, norm="ortho")``,
    so a patch's 2-D DCT is ``D @ X @ D.T`` and its inverse ``D.T @ Y @ D`` (batched matrix
    products: about 3x faster than pocketfft's short transforms on 8-64-cell patches)."""
    from scipy import fft

    return fft.dct(np.eye(n), norm="ortho", axis=0)


def coefficient_variance(n: int, correlation_cells: float) -> np.ndarray:
    """Variance (unit-variance noise) of each 2-D DCT coefficient of an ``n`` x ``n`` patch
    of white noise through a Gaussian of ``correlation_cells`` (0: white, all ones)."""
    if correlation_cells <= 0:
        return np.ones((n, n))
    basis = dct_basis(n)
    d = np.arange(n)
    r = np.exp(-((d[:, None] - d[None, :]) ** 2) / (4.0 * correlation_cells ** 2))
    v = np.einsum("ki,ij,kj->k", basis, r, basis)
    return np.outer(v, v)


def _dct2(x: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """2-D orthonormal DCT-II over the last two axes of ``x`` (patches of side ``len(basis)``)."""
    if len(basis) <= _MATMUL_MAX_CELLS:
        return basis @ x @ basis.T
    from scipy import fft

    return fft.dctn(x, axes=(-2, -1), norm="ortho", workers=1)


def _idct2(y: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_dct2`."""
    if len(basis) <= _MATMUL_MAX_CELLS:
        return basis.T @ y @ basis
    from scipy import fft

    return fft.idctn(y, axes=(-2, -1), norm="ortho", workers=1)


def _pass(padded: np.ndarray, n: int, step: int, gain_of, basis: np.ndarray, progress: ProgressBar | None = None) -> np.ndarray:
    """One sliding-window pass: each patch's DCT scaled by ``gain_of(coefficients, rows)``
    (returns the scaled coefficients and the weights), inverted and averaged back;
    ``progress.update(1)`` after each chunk of patch rows."""
    from numpy.lib.stride_tricks import sliding_window_view

    windows = sliding_window_view(padded, (n, n))[::step, ::step]
    height, width = padded.shape
    out = np.zeros(height * width)
    weight = np.zeros(height * width)
    rows, cols = windows.shape[:2]
    # Flat index in the padded map of cell (i, j) of the patch at (row a, column b) of a chunk:
    # (a * step + i) * width + b * step + j; the chunk's first row adds r0 * step * width.
    a = np.arange(_CHUNK_ROWS)[:, None, None, None] * step
    b = np.arange(cols)[None, :, None, None] * step
    i = np.arange(n)[None, None, :, None]
    j = np.arange(n)[None, None, None, :]
    index = (a + i) * width + b + j
    for r0 in range(0, rows, _CHUNK_ROWS):
        chunk = windows[r0:r0 + _CHUNK_ROWS]
        coeffs, w = gain_of(_dct2(chunk, basis), slice(r0, r0 + _CHUNK_ROWS))
        blocks = _idct2(coeffs, basis)
        h = chunk.shape[0]
        at = (index[:h] + r0 * step * width).ravel()
        w4 = np.broadcast_to(w[:, :, None, None], blocks.shape)
        out += np.bincount(at, weights=(blocks * w4).ravel(), minlength=out.size)  # overlap-add
        weight += np.bincount(at, weights=w4.ravel(), minlength=out.size)
        if progress is not None:
            progress.update(1)
    return (out / np.maximum(weight, 1e-300)).reshape(height, width)


#: The first stage's estimates :func:`denoise_local` can use: ``"threshold"`` (hard thresholding
#: of each patch's DCT, its own) or ``"learned"`` (:func:`palpation.learned_pilot.learned_pilot`,
#: a CNN trained on the project's generated skin; imports torch).
PILOTS = ("threshold", "learned")
#: The pilot used when none is named (``SurfaceParams.pilot``, ``--pilot``).
DEFAULT_PILOT = "threshold"


def _setup(z: np.ndarray, std_m: float, correlation_cells: float, n: int):
    """Patch side (reduced to the map), stride, DCT basis and per-coefficient noise variance."""
    n = int(min(n, min(z.shape)))
    return n, patch_stride(n), dct_basis(n), coefficient_variance(n, correlation_cells) * std_m ** 2


def _hard_pass(padded: np.ndarray, n: int, step: int, basis: np.ndarray, variance: np.ndarray,
               progress: ProgressBar | None = None) -> np.ndarray:
    """The first stage on the padded map: coefficients under :data:`HARD_THRESHOLD` noise sigmas zeroed."""
    threshold = HARD_THRESHOLD * np.sqrt(variance)

    def hard(coeffs, _rows):
        keep = np.abs(coeffs) > threshold
        keep[:, :, 0, 0] = True  # the patch's mean is not noise's to remove
        return coeffs * keep, 1.0 / np.maximum(keep.sum(axis=(2, 3)), 1)

    return _pass(padded, n, step, hard, basis, progress)


def threshold_pilot(z: np.ndarray, std_m: float, correlation_cells: float, n: int, progress: ProgressBar | None = None) -> np.ndarray:
    """The filter's own first stage alone (hard thresholding of each patch's DCT; float64, unit of
    ``z``): what :func:`denoise_local` uses as its pilot with ``pilot="threshold"``.  ``progress``:
    a ``tqdm`` bar advanced once per chunk of patch rows (:func:`pass_steps` steps)."""
    z = np.asarray(z, dtype=np.float64)
    n, step, basis, variance = _setup(z, std_m, correlation_cells, n)
    if not std_m > 0 or n < 4:
        return z.copy()
    return _hard_pass(np.pad(z, n, mode="reflect"), n, step, basis, variance, progress)[n:-n, n:-n]


def denoise_local(z: np.ndarray, std_m: float, correlation_cells: float, n: int,
                  pilot: np.ndarray | str | None = None, progress: ProgressBar | None = None) -> np.ndarray:
    """Two-stage sliding-window DCT Wiener filter of ``z`` (float64, unit of ``z``) for error of
    ``std_m`` rms correlated over ``correlation_cells`` (see the module docstring); ``n``: the
    patch side, cells (reduced to the map's smaller side).

    ``pilot``: the first stage's estimate.  ``None`` or ``"threshold"``: hard thresholding (the
    filter's own); ``"learned"``: :func:`palpation.learned_pilot.learned_pilot` with ``std_m`` as
    every cell's sigma (the threshold pilot refined by a CNN; loads torch and the shipped weights); a map (shape of ``z``, metres when
    ``z`` is): its patches stand in for the first stage.  Given the clean surface this is the
    *oracle* local Wiener filter (Dabov et al. 2007's "oracle" second step): an upper bound of
    what the filter could do with a perfect pilot, for benchmarks only
    (``palpation.bench_force_bound``).  The second stage, the empirical Wiener gain on the data,
    is the same for every pilot.

    ``progress``: a ``tqdm`` bar advanced once per chunk of patch rows (``2 x pass_steps``
    steps; one pass with a given map as the pilot); the caller announces them
    (:func:`announce_steps`), as it knows how many calls it makes (minutes on a 2000 x 2000 map:
    ``reports/surface_prepare.md``)."""
    z = np.asarray(z, dtype=np.float64)
    if isinstance(pilot, str) and pilot not in PILOTS:
        raise ValueError(f"denoise_local: pilot must be one of {PILOTS} or a map, got {pilot!r}")
    n, step, basis, variance = _setup(z, std_m, correlation_cells, n)
    if not std_m > 0 or n < 4:
        return z.copy()
    padded = np.pad(z, n, mode="reflect")
    if pilot is None or (isinstance(pilot, str) and pilot == "threshold"):
        pilot = _hard_pass(padded, n, step, basis, variance, progress)
    else:
        if isinstance(pilot, str):  # "learned"
            from palpation.learned_pilot import learned_pilot

            pilot = learned_pilot(z, std_m, correlation_cells, n, progress=progress)
        if np.shape(pilot) != z.shape:
            raise ValueError(f"denoise_local: pilot has shape {np.shape(pilot)}, z has {z.shape}")
        pilot = np.pad(np.asarray(pilot, dtype=np.float64), n, mode="reflect")
    from numpy.lib.stride_tricks import sliding_window_view

    pilot_windows = sliding_window_view(pilot, (n, n))[::step, ::step]

    def wiener(coeffs, rows):
        b2 = _dct2(pilot_windows[rows], basis) ** 2
        gain = b2 / (b2 + variance)
        gain[:, :, 0, 0] = 1.0
        return coeffs * gain, 1.0 / np.maximum(np.sum(gain * gain, axis=(2, 3)), 1e-12)

    out = _pass(padded, n, step, wiener, basis, progress)
    return out[n:-n, n:-n]
