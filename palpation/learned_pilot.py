"""A learned pilot for the locally adaptive Wiener filter: a prior on skin from a small CNN.

:func:`palpation.local_wiener.denoise_local` filters each patch's DCT with the empirical Wiener
gain ``B^2 / (B^2 + V)``, ``B`` the coefficients of a *pilot* estimate of the clean patch.  Its
own pilot (hard thresholding) cannot tell the furrows of a 30 µm grid from error correlated over
1.5 cells, which has the same slopes (``reports/force_bound.md``: the filter handed the clean
surface as its pilot reaches fidelity 0.81 where it reaches 0.69 with its own).  This pilot is
a residual CNN (:mod:`palpation.pilot_net`) trained on the project's generated skin
(:mod:`palpation.train_pilot`: the noise bench's *tuning* surface only, white and correlated
error): it knows what skin looks like.  Its output only *chooses the gains*; the Wiener stage
still filters the data, so a pilot that is wrong costs a gain, not a made-up furrow.

The network sees the map's high-pass (``z`` minus its Gaussian low-pass of
:data:`HIGHPASS_CELLS`, the dome) in units of the noise level, the per-cell noise map
(FFDNet-style) and what the threshold pilot would remove (:func:`network_inputs`): it *refines*
the threshold pilot with what it learned of skin.  It returns a correction in units of each
cell's own sigma, so a cell that says it is clean (sigma 0) keeps its height exactly.  torch is imported only here,
when this pilot is used.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
from scipy import ndimage

__all__ = ["learned_pilot", "network_inputs", "pilot_weights_path", "load_pilot", "HIGHPASS_CELLS",
           "SIGMA_FLOOR_M", "INFERENCE_THREADS", "TILE_CELLS"]

#: The dome is removed before the network sees the map: a Gaussian low-pass of this many cells.
HIGHPASS_CELLS = 16.0
#: Smallest noise level the inputs are normalised by, metres (a map that claims less is nearly clean).
SIGMA_FLOOR_M = 0.25e-6
#: torch threads for inference (the surface is prepared once, before the servo loop starts).
INFERENCE_THREADS = 2
#: Side of the tiles a large map is run in and their overlap on each side (cells; the core,
#: side - 2 x margin, and the margin are multiples of 8, so tiles keep the U-Net's pooling grid).
TILE_CELLS = 512
TILE_MARGIN_CELLS = 48
#: Where the shipped weights live, under ``assets/``.
WEIGHTS_PARTS = ("pilot", "pilot_net.pt")


def pilot_weights_path() -> Path:
    """Path of the shipped weights (``assets/pilot/pilot_net.pt``; it may be missing)."""
    from assets import ASSETS_DIR

    return ASSETS_DIR.joinpath(*WEIGHTS_PARTS)


def network_inputs(z: np.ndarray, sigma_m: np.ndarray, correlation_cells: float, n: int,
                   progress=None) -> tuple[np.ndarray, float]:
    """The network's three input channels (float32, (3, H, W)) and the level ``sigma_ref`` they
    are normalised by: ``z``'s high-pass over ``sigma_ref``, ``sigma_m / sigma_ref``, and
    ``(z - t) / sigma_ref`` with ``t`` the threshold pilot
    (:func:`palpation.local_wiener.threshold_pilot` at ``sigma_ref``, ``correlation_cells``,
    patches of ``n`` cells); ``sigma_ref`` = the rms of ``sigma_m``, at least
    :data:`SIGMA_FLOOR_M` (metres)."""
    from palpation.local_wiener import threshold_pilot

    z = np.asarray(z, dtype=np.float64)
    sigma = np.broadcast_to(np.asarray(sigma_m, dtype=np.float64), z.shape)
    ref = max(float(np.sqrt(np.mean(sigma ** 2))), SIGMA_FLOOR_M)
    high = z - ndimage.gaussian_filter(z, HIGHPASS_CELLS, mode="reflect")
    removed = z - threshold_pilot(z, ref, correlation_cells, n, progress)
    return np.stack([high / ref, sigma / ref, removed / ref]).astype(np.float32), ref


@functools.lru_cache(maxsize=4)
def _cached_net(path: str, mtime_ns: int):
    from palpation.pilot_net import load_pilot_net

    return load_pilot_net(path)


def load_pilot(path: str | os.PathLike | None = None):
    """The pilot network (eval mode) from ``path`` (default :func:`pilot_weights_path`), cached
    per file; :class:`palpation.pilot_net.PilotWeightsError` (one line) when missing or wrong."""
    path = Path(path) if path is not None else pilot_weights_path()
    if not path.is_file():
        from palpation.pilot_net import load_pilot_net

        load_pilot_net(path)  # raises the one-line error
    return _cached_net(str(path.resolve()), path.stat().st_mtime_ns)


def _run_tiled(net, x: np.ndarray) -> np.ndarray:
    """``net`` over ``x`` (2, H, W) in overlapping tiles (bounded memory); (H, W) float64."""
    import torch

    _, height, width = x.shape
    out = np.empty((height, width))
    core, margin = TILE_CELLS - 2 * TILE_MARGIN_CELLS, TILE_MARGIN_CELLS
    for r0 in range(0, height, core):
        for c0 in range(0, width, core):
            r1, c1 = min(r0 + core, height), min(c0 + core, width)
            a0, b0 = max(0, r0 - margin), max(0, c0 - margin)
            a1, b1 = min(height, r1 + margin), min(width, c1 + margin)
            tile = x[:, a0:a1, b0:b1]
            # the U-Net halves: a multiple of its factor, and at least twice it, so that its deepest
            # level is 2x2 (torch's reflect padding needs more than one cell)
            ph, pw = (max(-(-side // net.multiple) * net.multiple, 2 * net.multiple) - side
                      for side in tile.shape[1:])
            if ph or pw:
                tile = np.pad(tile, ((0, 0), (0, ph), (0, pw)), mode="reflect" if min(tile.shape[1:]) > max(ph, pw) else "symmetric")
            with torch.no_grad():
                y = net(torch.from_numpy(np.ascontiguousarray(tile))[None])[0, 0].numpy()
            out[r0:r1, c0:c1] = y[r0 - a0:r1 - a0, c0 - b0:c1 - b0]
    return out


def learned_pilot(z: np.ndarray, sigma_m: np.ndarray | float, correlation_cells: float, n: int,
                  weights: str | os.PathLike | None = None, progress=None) -> np.ndarray:
    """The learned estimate of the clean surface under ``z`` (float64, metres).

    Parameters
    ----------
    z : (H, W) array
        Noisy heights, metres.
    sigma_m : float or (H, W) array
        Each cell's noise standard deviation, metres (the map's ``z_std_m``, or the filter's own
        blind estimate as one number).  Where it is 0 the height is returned unchanged.
    correlation_cells : float
        The error's correlation length, cells (the filter's own estimate), for the threshold pilot.
    n : int
        Patch side of the threshold pilot, cells (:func:`palpation.local_wiener.patch_cells`).
    weights : path, optional
        Weights file (default the shipped ``assets/pilot/pilot_net.pt``).
    progress : tqdm bar, optional
        Advanced by the threshold pass (:func:`palpation.local_wiener.pass_steps` steps).

    Returns
    -------
    ``z - sigma * (e + c)``: ``e`` the error the threshold pilot removes and ``c`` the network's
    correction of it, in units of each cell's sigma (``c`` soft-clipped to 4).  Deterministic for a
    given machine (inference on :data:`INFERENCE_THREADS` threads).
    """
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 4:
        raise ValueError(f"learned_pilot: z must be a 2-D map of at least 4x4 cells, got shape {z.shape}")
    sigma = np.broadcast_to(np.asarray(sigma_m, dtype=np.float64), z.shape)
    if not np.any(sigma > 0):
        return z.copy()
    net = load_pilot(weights)
    x, _ = network_inputs(z, sigma, correlation_cells, n, progress)
    from depth.lightfield.strips import library_threads

    with library_threads(torch_threads=INFERENCE_THREADS):
        noise = _run_tiled(net, x)
    return z - sigma * (x[2] + noise)
