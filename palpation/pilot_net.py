"""The learned pilot's network: a tiny residual U-Net (torch), its weights file and loading.

Imported only by :mod:`palpation.learned_pilot` and :mod:`palpation.train_pilot`, inside the
functions that need it (torch is a heavy import: ``palpate --sim`` with the threshold pilot
never loads it).

Input (FFDNet-style, Zhang et al. 2018), three channels: the noisy heightfield's high-pass (the
map minus its Gaussian low-pass of :data:`palpation.learned_pilot.HIGHPASS_CELLS`) over the
noise level ``sigma_ref``, the per-cell noise map ``sigma / sigma_ref``, and the error the
threshold pilot removes, ``(z - threshold pilot) / sigma_ref``.  Output: a correction of that
error in units of the cell's own ``sigma``, softly clipped to :data:`MAX_NOISE_SIGMAS`
(``4 tanh(x/4)``); the pilot is ``z - sigma * (channel 3 + output)``, so a cell whose ``sigma``
is 0 keeps its height exactly, and an untrained (zero) output gives the threshold pilot back.

Architecture (levels of widths ``w_i``, reflect padding, ReLU): two 3x3 convs at full
resolution; per further level an average pool and two 3x3 convs; up: a 1x1 conv to the finer
width, bilinear x2, added to the skip, a 3x3 conv; a final 3x3 conv to one channel.  With the
shipped widths (16, 32, 48, 64) about 16 k multiply-adds per cell and a receptive field of about
80 cells (2.4 mm on a 30 µm grid: the furrow mesh is what tells furrows from error there).
"""

from __future__ import annotations

import os
import pickle
import warnings
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["PilotNet", "save_pilot", "load_pilot_net", "PilotWeightsError", "WEIGHTS_FORMAT", "MAX_NOISE_SIGMAS"]

#: Header of a weights file written by :func:`save_pilot`.
WEIGHTS_FORMAT = "palpation-learned-pilot-2"
#: Largest correction of a cell, in its own noise standard deviations (soft clip).
MAX_NOISE_SIGMAS = 4.0
#: Widths of the shipped network's levels (full resolution first).
DEFAULT_WIDTHS = (16, 32, 48, 64)


class PilotWeightsError(ValueError):
    """The learned pilot's weights file is missing or is not one :func:`save_pilot` wrote."""


def _conv(c_in: int, c_out: int, k: int = 3) -> nn.Conv2d:
    return nn.Conv2d(c_in, c_out, k, padding=k // 2, padding_mode="reflect" if k > 1 else "zeros")


class PilotNet(nn.Module):
    """Residual U-Net of ``len(widths)`` levels (widths per level); see the module docstring."""

    def __init__(self, widths: tuple[int, ...] = DEFAULT_WIDTHS, in_channels: int = 3):
        super().__init__()
        w = tuple(int(v) for v in widths)
        if len(w) < 2 or min(w) < 1:
            raise ValueError(f"PilotNet: widths must be at least two positive numbers, got {widths!r}")
        self.widths = w
        self.in_channels = int(in_channels)
        self.enc = nn.ModuleList(nn.Sequential(_conv(self.in_channels if i == 0 else w[i - 1], w[i]), nn.ReLU(), _conv(w[i], w[i]), nn.ReLU())
                                 for i in range(len(w)))
        self.reduce = nn.ModuleList(_conv(w[i + 1], w[i], 1) for i in range(len(w) - 1))
        self.dec = nn.ModuleList(nn.Sequential(_conv(w[i], w[i]), nn.ReLU()) for i in range(1, len(w) - 1))
        self.head = nn.Sequential(_conv(w[0], w[0]), nn.ReLU(), _conv(w[0], 1))

    @property
    def multiple(self) -> int:
        """The map's sides must be multiples of this (the U-Net halves ``levels - 1`` times)."""
        return 2 ** (len(self.widths) - 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (N, in_channels, H, W), H and W multiples of :attr:`multiple` -> the noise in sigmas, (N, 1, H, W)."""
        skips = [self.enc[0](x)]
        for enc in self.enc[1:]:
            skips.append(enc(F.avg_pool2d(skips[-1], 2)))
        y = skips[-1]
        for i in reversed(range(len(self.widths) - 1)):
            y = skips[i] + F.interpolate(self.reduce[i](y), scale_factor=2, mode="bilinear", align_corners=False)
            y = self.dec[i - 1](y) if i > 0 else self.head(y)
        return MAX_NOISE_SIGMAS * torch.tanh(y / MAX_NOISE_SIGMAS)


def save_pilot(net: PilotNet, path: str | os.PathLike, meta: dict | None = None) -> None:
    """Write ``net``'s weights (a plain dict of tensors, strings and numbers: loadable with
    ``torch.load(weights_only=True)``) atomically to ``path``."""
    import io

    from depth.fileio import atomic_save_bytes

    buffer = io.BytesIO()
    torch.save({"format": WEIGHTS_FORMAT, "widths": list(net.widths), "in_channels": net.in_channels, "meta": dict(meta or {}),
                "state_dict": net.state_dict()}, buffer)
    atomic_save_bytes(path, buffer.getvalue())


def load_pilot_net(path: str | os.PathLike) -> PilotNet:
    """The network saved by :func:`save_pilot` at ``path``, in eval mode.

    Raises
    ------
    PilotWeightsError
        One line naming the file: missing, not a torch file, or not a learned pilot's weights.
    """
    path = Path(path)
    if not path.is_file():
        raise PilotWeightsError(f"learned pilot weights not found: {path} (train them with "
                                "`python -m palpation.train_pilot --out DIR`, or use the threshold pilot)")
    from depth.fileio import MAX_WEIGHTS_BYTES, check_zip_sizes

    check_zip_sizes(path, MAX_WEIGHTS_BYTES, error=PilotWeightsError, what="weights archive")  # before torch reads it
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise PilotWeightsError(f"{path}: refused to load: it holds pickled Python objects, not the learned "
                                f"pilot's weights ({str(exc).splitlines()[0]})") from None
    except Exception as exc:  # noqa: BLE001 - torch raises many types for corrupt files
        raise PilotWeightsError(f"{path}: not a readable torch weights file ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != WEIGHTS_FORMAT:
        raise PilotWeightsError(f"{path}: not a learned pilot's weights file (no {WEIGHTS_FORMAT!r} header)")
    try:
        net = PilotNet(tuple(payload["widths"]), int(payload["in_channels"]))
        net.load_state_dict(payload["state_dict"])
    except (KeyError, RuntimeError, TypeError, ValueError) as exc:
        raise PilotWeightsError(f"{path}: the learned pilot's weights do not fit its network "
                                f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") from None
    return net.eval()
