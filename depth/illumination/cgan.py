"""pix2pix conditional GAN for illumination-insensitive skin views (Sec. 3.1 of Ko et al. 2018),
with a generator that keeps sub-pixel parallax (issue 11).

The paper uses the CGAN of Isola et al. 2017 (its Fig. 3, ref. [43]): a U-Net generator, a
70 x 70 PatchGAN discriminator on the (input, output) pair, BCE-with-logits GAN loss + 100 * L1,
Adam lr 2e-4, betas (0.5, 0.999), weights N(0, 0.02).  The discriminator, the losses and the
optimiser follow the reference implementation (``pytorch-CycleGAN-and-pix2pix``).

The generator does not: the reference's stride-2 4x4 convolutions and transposed convolutions
alias, so texture finer than 0.2 cycles/px stays locked to the pixel grid and a sub-pixel shift
of the input does not reach the output (measured on the old generator, file version 1: 0.07 of
a half-pixel shift survived at 0.3-0.45 cycles/px).  Depth matching lives on exactly those
sub-pixel shifts, so the generator of file version 2 (:class:`UNetGenerator`) is built to be
shift-equivariant (Zhang 2019, "Making convolutional networks shift-invariant again"; Karras et
al. 2021, "Alias-free GANs"):

* every level has two 3 x 3 stride-1 convolutions (``padding_mode`` reflect: no texture pinned
  to the image border, unlike zero padding);
* down-sampling is a blur-pool: a fixed 5-tap binomial low-pass (``[1 4 6 4 1] / 16`` in each
  axis, 0.25 of the signal left at 0.25 cycles/px) and then every other sample;
* up-sampling is resize-then-convolve: zero insertion, the same binomial as interpolator (gain 4),
  then a 3 x 3 convolution - no transposed convolution;
* the full-resolution level (which alone carries texture above 0.25 cycles/px) has no sampling
  at all; every size is accepted without padding (odd sizes are cropped back after up-sampling).

Sizes for CPU training (2 shared cores instead of the reference's GPU): widths 16..64 over 4
levels (reference ``unet_256``: 64..512 over 8), about 0.3 M parameters; the receptive field of
the bottleneck (1/8 resolution, two 3 x 3 convolutions per level) is about 90 px, enough for the
shading of a 64-96 px training crop.  Batch norm runs in ``eval`` mode at inference (running
statistics: a view's output does not depend on the other views in its batch); there is no dropout.

Weights are saved as a ``state_dict`` with the architecture's config and the file version, and
loaded with ``torch.load(weights_only=True)``; a version-1 file gets a one-line error.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from depth.lightfield.strips import library_threads

__all__ = [
    "GeneratorConfig", "DiscriminatorConfig", "UNetGenerator", "PatchDiscriminator", "CGANWeightsError",
    "init_weights", "save_generator", "torch_threads", "SINGLE_VIEW_THREADS", "load_generator", "run_generator", "cgan_views",
    "default_weights_path", "CHECKPOINT_FORMAT", "FILE_VERSION", "blur_downsample", "blur_upsample",
    "apply_gain_fields", "exposure_scale", "cached_generator", "SingleViewPass", "generator_peak_bytes",
    "GENERATOR_FLOATS_PER_CHANNEL_PX", "GENERATOR_FLOATS_PER_PX", "GENERATOR_FIXED_BYTES",
]

#: Identifies a generator file of this project.
CHECKPOINT_FORMAT = "skin-palpation/pix2pix-generator"
#: Version 1: the pix2pix U-Net (stride-2 / transposed convolutions); version 2: the
#: shift-equivariant U-Net predicting the image; version 3: the same U-Net with the choice of
#: head (``output``: a gain field or the image).
FILE_VERSION = 3
_FILE_VERSION = FILE_VERSION
_READABLE_VERSIONS = (2, 3)

_BINOMIAL5 = (1.0, 4.0, 6.0, 4.0, 1.0)
#: What the generator's head predicts (:class:`GeneratorConfig` ``output``).
OUTPUTS = ("gain", "image")
_MAX_LOG_GAIN = 3.0  # |log gain| and |log exponent| stay below this (tanh-bounded)
_GAIN_EPS = 1e-3
_GAIN_HEAD_SCALE = 10.0
_REFERENCE_MEAN = 0.5  # the gain head's input is exposure-normalised to this mean (about the references')


class CGANWeightsError(ValueError):
    """A weights file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class GeneratorConfig:
    """Architecture of :class:`UNetGenerator` (widths double per level up to ``max_width``)."""

    in_channels: int = 3
    out_channels: int = 3
    base_width: int = 16
    max_width: int = 64
    depth: int = 4  # levels, the first at full resolution
    padding: str = "reflect"  # of the 3 x 3 convolutions: "reflect" or "circular"
    output: str = "gain"  # "gain": a smooth gain/exponent field applied to the input; "image": the image itself
    gain_smoothing: int = 1  # binomial (sigma 1 px) passes over the gain field ("gain" output)

    def __post_init__(self) -> None:
        if not 2 <= self.depth <= 7:
            raise ValueError(f"GeneratorConfig.depth must be in 2..7, got {self.depth}")
        if self.base_width < 1 or self.max_width < self.base_width:
            raise ValueError(f"GeneratorConfig widths invalid: base {self.base_width}, max {self.max_width}")
        if self.padding not in ("reflect", "circular"):
            raise ValueError(f"GeneratorConfig.padding must be 'reflect' or 'circular', got {self.padding!r}")
        if self.output not in OUTPUTS:
            raise ValueError(f"GeneratorConfig.output must be one of {OUTPUTS}, got {self.output!r}")
        if self.output == "gain" and self.in_channels != self.out_channels:
            raise ValueError("GeneratorConfig.output 'gain' needs in_channels == out_channels")
        if not 0 <= self.gain_smoothing <= 8:
            raise ValueError(f"GeneratorConfig.gain_smoothing must be in 0..8, got {self.gain_smoothing}")

    def widths(self) -> list[int]:
        return [min(self.base_width * 2**i, self.max_width) for i in range(self.depth)]


@dataclass(frozen=True)
class DiscriminatorConfig:
    """Architecture of :class:`PatchDiscriminator` (3 layers = the 70 x 70 PatchGAN)."""

    in_channels: int = 6
    base_width: int = 16
    n_layers: int = 3


def _binomial_kernel(channels: int, gain: float, like: torch.Tensor) -> torch.Tensor:
    b = torch.tensor(_BINOMIAL5, dtype=like.dtype, device=like.device)
    k = torch.outer(b, b) / b.sum() ** 2 * gain
    return k.expand(channels, 1, 5, 5)


def _pad_mode(mode: str, size: tuple[int, int]) -> str:
    return mode if min(size) > 2 else "replicate"


def blur_downsample(x: torch.Tensor, mode: str = "reflect") -> torch.Tensor:
    """Blur-pool: 5-tap binomial low-pass, then every other sample (N, C, ceil(H/2), ceil(W/2))."""
    c = x.shape[1]
    y = nn.functional.pad(x, (2, 2, 2, 2), mode=_pad_mode(mode, x.shape[2:]))
    y = nn.functional.conv2d(y, _binomial_kernel(c, 1.0, x), groups=c)
    return y[:, :, ::2, ::2]


def blur_upsample(x: torch.Tensor, size: tuple[int, int], mode: str = "reflect") -> torch.Tensor:
    """Zero insertion and the binomial interpolator (gain 4), cropped to ``size`` (the skip's size)."""
    n, c, h, w = x.shape
    z = x.new_zeros((n, c, 2 * h, 2 * w))
    z[:, :, ::2, ::2] = x
    z = nn.functional.pad(z, (2, 2, 2, 2), mode=_pad_mode(mode, z.shape[2:]))
    y = nn.functional.conv2d(z, _binomial_kernel(c, 4.0, x), groups=c)
    return y[:, :, :size[0], :size[1]]


def _conv_block(cin: int, cout: int, padding: str, norm: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, 3, 1, 1, bias=not norm, padding_mode=padding)]
    if norm:
        layers.append(nn.BatchNorm2d(cout))
    layers.append(nn.LeakyReLU(0.2))
    return nn.Sequential(*layers)


class UNetGenerator(nn.Module):
    """Shift-equivariant U-Net: blur-pool down, binomial up + 3 x 3 conv, skip concatenation."""

    def __init__(self, config: GeneratorConfig = GeneratorConfig()) -> None:
        super().__init__()
        self.config = config
        w, pad = config.widths(), config.padding
        enc = []
        for i in range(config.depth):
            cin = config.in_channels if i == 0 else w[i - 1]
            enc.append(nn.Sequential(_conv_block(cin, w[i], pad, norm=i > 0), _conv_block(w[i], w[i], pad, norm=True)))
        self.encoders = nn.ModuleList(enc)
        self.ups = nn.ModuleList([_conv_block(w[i], w[i - 1], pad, norm=True) for i in reversed(range(1, config.depth))])
        self.decoders = nn.ModuleList([_conv_block(2 * w[i - 1], w[i - 1], pad, norm=True)
                                       for i in reversed(range(1, config.depth))])
        head_channels = 2 * config.out_channels if config.output == "gain" else config.out_channels
        self.head = nn.Conv2d(w[0], head_channels, 1)

    @property
    def multiple(self) -> int:
        """Input sizes must be multiples of this: 1 (any size; kept for callers of version 1)."""
        return 1

    def _features(self, x: torch.Tensor) -> torch.Tensor:
        """The U-Net's full-resolution features (N, base_width, H, W), before the head."""
        mode = self.config.padding
        skips = []
        for i, enc in enumerate(self.encoders):
            if i > 0:
                x = blur_downsample(x, mode)
            x = enc(x)
            skips.append(x)
        x = skips.pop()
        for up, dec in zip(self.ups, self.decoders):
            skip = skips.pop()
            x = up(blur_upsample(x, skip.shape[2:], mode))
            x = dec(torch.cat([x, skip], dim=1))
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.config.output == "image":
            return torch.tanh(self.head(self._features(x)))
        return apply_gain_fields(x, *self._bounded_fields(self.head(self._features(x))))

    def fields(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The gain head's correction fields of ``x`` (N, C, H, W) in [-1, 1]: log gain ``a`` and
        log tone exponent ``b``, each (N, C, H, W), smoothed and bounded.

        ``forward(x) == apply_gain_fields(x, *fields(x))``; a caller may apply the same fields to
        other images (:mod:`depth.illumination.shared_correction`: one view's correction for all
        views of a light field).

        Raises
        ------
        ValueError
            The generator has the image head (``config.output == "image"``): it has no fields.
        """
        if self.config.output != "gain":
            raise ValueError(f"UNetGenerator.fields needs the gain head (config.output 'gain'), "
                             f"this generator has {self.config.output!r}")
        return self._bounded_fields(self.head(self._features(x)))

    def _bounded_fields(self, head: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The head's output scaled by :data:`_GAIN_HEAD_SCALE`, smoothed (``gain_smoothing``
        binomial passes, sigma 1 px each: at 0.3 cycles/px the fields carry at most 17 % (one pass)
        of their own detail) and tanh-bounded to ``|a|, |b| <= _MAX_LOG_GAIN``.  The scale is a 10x
        learning rate for the fields, which must reach log-gains of order 1; the head's weights start
        at 0 (:func:`init_weights`): the untrained generator returns the exposure-normalised input."""
        c = self.config.out_channels
        fields = head * _GAIN_HEAD_SCALE
        for _ in range(self.config.gain_smoothing):
            pad = nn.functional.pad(fields, (2, 2, 2, 2), mode=_pad_mode(self.config.padding, fields.shape[2:]))
            fields = nn.functional.conv2d(pad, _binomial_kernel(2 * c, 1.0, fields), groups=2 * c)
        log_gain = _MAX_LOG_GAIN * torch.tanh(fields[:, :c] / _MAX_LOG_GAIN)
        log_exponent = _MAX_LOG_GAIN * torch.tanh(fields[:, c:] / _MAX_LOG_GAIN)
        return log_gain, log_exponent


def exposure_scale(inp: torch.Tensor) -> torch.Tensor:
    """Per image (N, 1, 1, 1): the factor that brings ``inp`` (in [-1, 1]) to a mean of
    :data:`_REFERENCE_MEAN` in [0, 1] (the gain head's global exposure normalisation)."""
    x01 = ((inp + 1.0) * 0.5).clamp(0.0, 1.0)
    return _REFERENCE_MEAN / x01.mean(dim=(1, 2, 3), keepdim=True).clamp_min(_GAIN_EPS)


def apply_gain_fields(inp: torch.Tensor, log_gain: torch.Tensor, log_exponent: torch.Tensor,
                      scale: torch.Tensor | float | None = None) -> torch.Tensor:
    """The gain head's correction ``exp(a) * (x_n + eps)^exp(b) - eps`` per channel.

    ``inp`` (N, C, H, W) in [-1, 1]; ``log_gain`` ``a`` and ``log_exponent`` ``b`` broadcast to it
    (:meth:`UNetGenerator.fields`).  ``x_n`` is the input in [0, 1] times ``scale`` (default
    :func:`exposure_scale` of ``inp``: each image scaled to a mean of :data:`_REFERENCE_MEAN`, a
    global exposure normalisation, which commutes with shifts).  The correction is a field of gains
    and tone exponents, so the input's texture (and its parallax) passes through by construction.
    Returned in [-1, 1] like the image head (unclipped).
    """
    x01 = ((inp + 1.0) * 0.5).clamp(0.0, 1.0)
    x01 = x01 * (exposure_scale(inp) if scale is None else scale)
    out01 = torch.exp(log_gain) * (x01 + _GAIN_EPS) ** torch.exp(log_exponent) - _GAIN_EPS
    return out01 * 2.0 - 1.0


class PatchDiscriminator(nn.Module):
    """PatchGAN: a map of real/fake logits, each judging one (input, output) patch."""

    def __init__(self, config: DiscriminatorConfig = DiscriminatorConfig()) -> None:
        super().__init__()
        self.config = config
        bw = config.base_width
        layers: list[nn.Module] = [nn.Conv2d(config.in_channels, bw, 4, 2, 1), nn.LeakyReLU(0.2)]
        width = bw
        for n in range(1, config.n_layers + 1):
            stride = 2 if n < config.n_layers else 1
            nxt = bw * min(2**n, 8)
            layers += [nn.Conv2d(width, nxt, 4, stride, 1, bias=False), nn.BatchNorm2d(nxt), nn.LeakyReLU(0.2)]
            width = nxt
        layers.append(nn.Conv2d(width, 1, 4, 1, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, condition: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([condition, image], dim=1))


def init_weights(module: nn.Module, gain: float = 0.02) -> None:
    """pix2pix initialisation: conv weights N(0, gain), BN weights N(1, gain), biases 0; a gain head's weights 0."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.normal_(m.weight, 0.0, gain)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.normal_(m.weight, 1.0, gain)
            nn.init.zeros_(m.bias)
    for m in module.modules():  # a gain head starts as the identity (exposure-normalised input)
        if isinstance(m, UNetGenerator) and m.config.output == "gain":
            nn.init.zeros_(m.head.weight)


def save_generator(generator: UNetGenerator, path: str | os.PathLike, extra: dict[str, Any] | None = None,
                   half: bool = True) -> None:
    """Save ``generator`` as ``{format, version, config, state_dict, extra}`` atomically.

    ``half`` stores floating tensors as float16 (halves the file; loading restores float32).
    """
    import io

    from depth.fileio import atomic_save_bytes

    state = {k: (v.detach().half() if half and v.is_floating_point() else v.detach()).clone()
             for k, v in generator.state_dict().items()}
    payload = {"format": CHECKPOINT_FORMAT, "version": _FILE_VERSION, "config": asdict(generator.config),
               "state_dict": state, "extra": extra or {}}
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_save_bytes(path, buf.getvalue())


def _read_payload(path: Path) -> dict:
    import pickle

    if not path.is_file():
        raise CGANWeightsError(f"CGAN weights file not found: {path}")
    import warnings

    from depth.fileio import MAX_WEIGHTS_BYTES, check_zip_sizes

    check_zip_sizes(path, MAX_WEIGHTS_BYTES, error=CGANWeightsError, what="weights archive")  # before torch reads it

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # torch's note on foreign pickle protocols
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CGANWeightsError(
            f"{path}: refused to load: it holds pickled Python objects, not a state_dict "
            f"(only weights saved by depth.illumination.cgan.save_generator are accepted): {str(exc).splitlines()[0]}"
        ) from None
    except Exception as exc:  # noqa: BLE001 - torch raises many types for corrupt files (struct.error, ...)
        raise CGANWeightsError(f"{path}: not a readable torch weights file ({type(exc).__name__}: {exc})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CGANWeightsError(
            f"{path}: not a generator saved by depth.illumination.cgan.save_generator (no {CHECKPOINT_FORMAT!r} header); "
            "a bare state_dict of another network cannot be used"
        )
    return payload


def load_generator(path: str | os.PathLike, expected: GeneratorConfig | None = None) -> UNetGenerator:
    """Load a generator saved by :func:`save_generator` (``weights_only=True``), in eval mode.

    Raises
    ------
    CGANWeightsError
        Missing file, a pickled object, a file of another format, an architecture other than
        ``expected`` (when given), or weights that do not fit the stored architecture.
    """
    p = Path(path)
    payload = _read_payload(p)
    version = payload.get("version")
    if version not in _READABLE_VERSIONS:
        raise CGANWeightsError(
            f"{p}: generator file version {version!r} "
            + ("(the pix2pix U-Net with stride-2 and transposed convolutions, not shift-equivariant) "
               if version == 1 else "")
            + f"is not supported; this version reads file versions {_READABLE_VERSIONS}: retrain with palpate train-cgan")
    names = {f.name for f in fields(GeneratorConfig)}
    raw = payload.get("config")
    if version == 2 and isinstance(raw, dict):  # version 2 had only the image head
        raw = {**raw, "output": "image", "gain_smoothing": 0}
    if not isinstance(raw, dict) or set(raw) != names:
        raise CGANWeightsError(f"{p}: architecture config missing or of another version: {raw!r}")
    try:
        config = GeneratorConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in raw.items()})
    except (TypeError, ValueError) as exc:
        raise CGANWeightsError(f"{p}: invalid architecture config: {exc}") from None
    if expected is not None and config != expected:
        raise CGANWeightsError(f"{p}: architecture {config} differs from the expected {expected}")
    model = UNetGenerator(config)
    state = payload.get("state_dict")
    if not isinstance(state, dict):
        raise CGANWeightsError(f"{p}: no state_dict")
    try:
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    except (RuntimeError, AttributeError) as exc:
        first = str(exc).splitlines()[0]
        raise CGANWeightsError(f"{p}: weights do not fit the architecture {config}: {first}") from None
    model.eval()
    return model


def default_weights_path() -> Path:
    """The bundled, trained generator (``assets/cgan/generator.pt``)."""
    from assets import asset_path

    return asset_path("cgan", "generator.pt")


@functools.lru_cache(maxsize=4)
def _cached_generator(path: str, mtime_ns: int) -> UNetGenerator:
    return load_generator(path)


def run_generator(model: UNetGenerator, views: np.ndarray, batch_size: int = 8) -> np.ndarray:
    """Apply ``model`` to views (N, H, W, 3) float32 in [0, 1]; any H, W (no padding to a multiple).

    Runs in eval mode under ``torch.no_grad`` with the thread count set by
    ``torch.set_num_threads``; returns float32 (N, H, W, 3) in [0, 1].
    """
    views = np.asarray(views, dtype=np.float32)
    if views.ndim != 4 or views.shape[-1] != model.config.in_channels:
        raise ValueError(f"views must have shape (N, H, W, {model.config.in_channels}), got {views.shape}")
    if not np.all(np.isfinite(views)):
        raise ValueError("views contain NaN or infinite values")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    n, h, w, _ = views.shape
    model.eval()
    out = np.empty((n, h, w, model.config.out_channels), dtype=np.float32)
    with torch.no_grad():
        for start in range(0, n, batch_size):
            x = torch.from_numpy(views[start:start + batch_size]).permute(0, 3, 1, 2) * 2.0 - 1.0
            y = model(x)
            out[start:start + batch_size] = ((y + 1.0) * 0.5).clamp(0, 1).permute(0, 2, 3, 1).numpy()
    return out


#: torch threads of a single view's generator pass (the depth pipeline's guide, the shared correction):
#: the convolutions' bits depend on the thread count (measured on the bundled sample: up to 1.8e-7
#: between 1 and 2 threads), so a fixed count keeps the map the same whatever the machine's core count.
SINGLE_VIEW_THREADS = 1


#: :func:`generator_peak_bytes`: float32 per pixel per channel of the first two levels' widths, the
#: per-pixel float32 beside them (the 3-channel input, its padded copies, the head, the fields) and the
#: bytes of any size.  A least-squares fit on ``python -m depth.bench.cgan_memory``'s tuned rows
#: (2.87, 14.5 and 1.1 MiB), rounded up; its held-out rows are in ``assets/docs/reports/bench_cgan_memory.md``.
GENERATOR_FLOATS_PER_CHANNEL_PX = 2.9
GENERATOR_FLOATS_PER_PX = 15.0
GENERATOR_FIXED_BYTES = 2**20


def generator_peak_bytes(config: GeneratorConfig, height: int, width: int, n_views: int = 1) -> int:
    """Bytes one pass of a :class:`UNetGenerator` of ``config`` over ``n_views`` views of ``height``
    x ``width`` px holds at its peak (estimate; torch's CPU tensors under ``no_grad``).

    ``4 * n_views * height * width * (GENERATOR_FLOATS_PER_CHANNEL_PX * (w0 + w1)
    + GENERATOR_FLOATS_PER_PX) + GENERATOR_FIXED_BYTES`` with ``w0``, ``w1`` the widths of the
    full- and half-resolution levels: the peak is the last up-sampling to full resolution, where the
    zero-inserted, padded and filtered copies of the half-resolution features (``w1`` channels) sit
    beside the full-resolution skip (``w0``); the coarser levels hold a quarter or less per level.
    Measured for the bundled generator (widths 16, 32): 591 bytes per pixel, 83 MiB on one 380² view.
    """
    w = config.widths()
    floats_per_px = GENERATOR_FLOATS_PER_CHANNEL_PX * (w[0] + w[1]) + GENERATOR_FLOATS_PER_PX
    return int(math.ceil(4.0 * floats_per_px * n_views * height * width)) + GENERATOR_FIXED_BYTES


def torch_threads(n: int) -> contextlib.AbstractContextManager[None]:
    """Run the block with ``n`` torch intra-op threads, then restore the previous count
    (:func:`depth.lightfield.strips.library_threads`, which says why such blocks belong in one thread)."""
    return library_threads(torch_threads=n)


def cached_generator(weights: str | os.PathLike | None = None) -> UNetGenerator:
    """The generator of ``weights`` (default: the bundled one, :func:`default_weights_path`), loaded
    once per file and modification time."""
    p = Path(weights) if weights is not None else default_weights_path()
    if not p.is_file():
        raise CGANWeightsError(f"CGAN weights file not found: {p}")
    return _cached_generator(str(p.resolve()), p.stat().st_mtime_ns)


@dataclass(frozen=True, eq=False)
class SingleViewPass:
    """The generator's output of one view, handed from one pipeline stage to the next.

    The depth pipeline's chain (``normalise="cgan_shared"``, ``guide="cgan"``) runs the generator on
    the centre view once: the shared correction returns this record of its pass
    (:func:`depth.illumination.normalise.normalise_lightfield_with_centre_pass`) and the guide
    stage gives it to :func:`cgan_views` (``centre_pass=``), which uses its output only for the
    same ``model`` and a bit-identical view.

    Attributes
    ----------
    model : UNetGenerator
        The generator that ran.
    view : numpy.ndarray
        Its input (H, W, C) float32 in [0, 1] (a copy).
    output : numpy.ndarray
        Its output (H, W, C) float32 in [0, 1].
    """

    model: UNetGenerator
    view: np.ndarray
    output: np.ndarray

    def output_for(self, model: UNetGenerator, view: np.ndarray) -> np.ndarray | None:
        """A copy of :attr:`output` when ``model`` is :attr:`model` and ``view`` (H, W, C) has
        :attr:`view`'s bits; else None (the generator must run)."""
        view = np.asarray(view)
        same = (model is self.model and view.dtype == self.view.dtype and view.shape == self.view.shape
                and np.array_equal(view.view(np.uint32), self.view.view(np.uint32)))  # bits, not values (-0.0)
        return self.output.copy() if same else None


def cgan_views(views: np.ndarray, weights: str | os.PathLike | None = None, batch_size: int = 8,
               centre_pass: SingleViewPass | None = None, **_: Any) -> np.ndarray:
    """The ``"cgan"`` method of :mod:`depth.illumination.normalise`: the generator applied to every view.

    ``weights`` defaults to the bundled generator (:func:`default_weights_path`); the loaded
    model is cached per file.  A single view that ``centre_pass`` (:class:`SingleViewPass`) holds
    for the same generator and bit-identical input is not run again; a single view runs on
    :data:`SINGLE_VIEW_THREADS` torch threads (the same bits whatever the machine's core count);
    several views run on the current thread count, whose rounding their bits follow.
    """
    model = cached_generator(weights)
    views = np.asarray(views, dtype=np.float32)
    if views.ndim == 4 and views.shape[0] == 1 and views.shape[-1] == model.config.in_channels:
        known = None if centre_pass is None else centre_pass.output_for(model, views[0])
        if known is not None:
            return known[None]
        with torch_threads(SINGLE_VIEW_THREADS):
            return run_generator(model, views, batch_size=batch_size)
    return run_generator(model, views, batch_size=batch_size)
