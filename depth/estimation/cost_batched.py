"""The cost stage in batches (torch): views × labels at once, on CPU cores or a CUDA GPU.

The same costs as :func:`depth.estimation.cost.build_cost_volumes` (Eq. 5-11 of Ko et al. 2018;
that module's docstring defines every term), computed for a block of ``views × labels`` pairs at
a time instead of one 380² plane at a time:

1. each view's channels (RGB, the bilateral V channel of Eq. 9, the validity weight) are
   padded by reflection exactly as :class:`depth.estimation.shift.PhaseShifter` pads them and
   transformed once (``torch.fft.rfft2``, a block of views at once);
2. Eq. 5's phase ramps ``exp(2πi (ky dy + kx dx))`` of every (view, label) pair of the block
   are one broadcast product, and one batched ``irfft2`` returns all the shifted planes;
3. the terms - truncated SAD over RGB (Eq. 7), truncated squared gradient differences of the
   grey image and of V (Eq. 8), truncated SSD of V (Eq. 10) - are tensor expressions over the
   block; they are combined with Eq. 6 and 9's weights right away, weighted (the view's
   validity at ``l + Δl`` times the fixed weights: the centre's validity at ``l``, the
   per-pixel sample weights, the per-view weight) and summed over the views of the block into
   a C_μ1 and a C_μ2 accumulator (plus the weight sum).

So the stage holds two cost accumulators instead of four, and the block size is chosen from a
memory budget (:func:`plan_batches`, estimated before anything is allocated).  A new per-view
or per-pixel weight enters at :meth:`_Context.fixed_weights` (fixed in the centre's frame) or
:meth:`_Context.pair_costs` (moving with the label) as one more tensor broadcast over the block.

Three shifts are batched: Eq. 5's phase shift (step 2), and two separable kernels
(:meth:`_Context.shifted_separable`: a translation is one pair of 1-D filters per shift, the
integer part by slicing): ``"sinc"``, the 8-tap Lanczos kernel of
:class:`depth.estimation.shift.SeparableShifter` (Eq. 5's band-limited shift approximated at a
fraction of an inverse FFT's cost), and ``"cubic"``, OpenCV's bicubic translation (Keys' kernel
at the exact coordinate as OpenCV 5 interpolates).  On the CPU the separable shifts run in
``cv2.sepFilter2D`` (all channels of a view in one call), on a GPU as torch slices and sums;
``"linear"`` stays with OpenCV (:mod:`depth.estimation.cost`).  ``tests/depth/test_cost_batched.py`` checks that both paths
give the same costs (float32 tolerance) and the same labels.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from depth.estimation.cost import direction_weight, window_mean
from depth.estimation.shift import _TAPS, SeparableShifter, padded_shape
from depth.lightfield.strips import library_threads

__all__ = ["BATCHED_SHIFTS", "COMPUTE_CHOICES", "ComputeError", "resolve_device", "BatchPlan", "plan_batches",
           "batched_cost_bytes", "accumulator_count", "build_cost_volumes_batched", "CUDA_INSTALL_HINT"]

COMPUTE_CHOICES = ("auto", "cpu", "cuda")
#: Shift methods the batched cost stage implements (:func:`build_cost_volumes_batched`).
BATCHED_SHIFTS = ("phase", "sinc", "cubic")
#: How to get a CUDA build of torch (also in assets/docs/performance.md).
CUDA_INSTALL_HINT = ("install a CUDA build of torch, e.g. `pip install torch --index-url "
                     "https://download.pytorch.org/whl/cu126`")
#: Pairs per block on the CPU: a block's 5 spectra and planes (about 3 MiB) stay in the caches;
#: measured on 380² views, 1 pair: 7.0 ms CPU per pair, 7 labels: 9.4 ms, 4 views: 9.6 ms.
CPU_PAIRS = 1
#: Separable shifts (sinc, cubic) on the CPU by OpenCV's sepFilter2D (else torch slices, the GPU form).
OPENCV_SEPARABLE_ON_CPU = True
#: Bytes of (H, W) float32 temporaries per pair of a block (the term tensors), in planes.
_TEMP_PLANES = 16


class ComputeError(ValueError):
    """A compute device that cannot be used (the message says why and what to do)."""


def resolve_device(compute: str = "auto") -> str:
    """``"cpu"`` or ``"cuda"`` for ``compute`` in :data:`COMPUTE_CHOICES`.

    ``"auto"`` is CUDA when torch sees a GPU, else the CPU; ``"cuda"`` without one raises
    :class:`ComputeError` with a one-line message saying how to install a CUDA build.
    """
    if compute not in COMPUTE_CHOICES:
        raise ComputeError(f"compute must be one of {', '.join(COMPUTE_CHOICES)}, got {compute!r}")
    if compute == "cpu":
        return "cpu"
    import torch

    if torch.cuda.is_available():
        return "cuda"
    if compute == "cuda":
        why = ("was built without CUDA" if torch.version.cuda is None
               else f"(CUDA {torch.version.cuda}) sees no GPU")
        raise ComputeError(f"compute 'cuda' asked for, but torch {torch.__version__} {why}: {CUDA_INSTALL_HINT}, "
                           f"or use compute 'cpu'")
    return "cpu"


@dataclass(frozen=True)
class BatchPlan:
    """Block sizes of the batched cost stage and the peak memory they need (bytes)."""

    views_per_block: int
    labels_per_block: int
    padded_shape: tuple[int, int]
    channels: int
    peak_bytes: int


def batched_cost_bytes(n_labels: int, height: int, width: int, channels: int, padded: tuple[int, int],
                       views_per_block: int, labels_per_block: int, n_views: int = 0,
                       on_device_inputs: bool = False, accumulators: int = 3) -> int:
    """Peak bytes of :func:`build_cost_volumes_batched` beyond its numpy inputs (estimate), per worker.

    The ``accumulators`` (L, H, W) float32 sums (C_μ1, C_μ2, weights; 5 with split halves), the spectra of a block of views
    (complex64), per pair of a block the phase-shifted spectrum (complex64), the shifted
    planes (float32) and the term temporaries, and on a GPU a copy of the inputs.
    """
    hp, wp = padded
    wr = wp // 2 + 1
    plane = 4 * height * width
    pairs = views_per_block * labels_per_block
    total = accumulators * n_labels * plane
    total += views_per_block * channels * (hp * wp * 4 + hp * wr * 8)
    total += pairs * (channels * (hp * wr * 8 + hp * wp * 4) + hp * wr * 8 + _TEMP_PLANES * plane)
    if on_device_inputs:
        total += (n_views + 1) * channels * plane
    return int(total)


def plan_batches(n_labels: int, height: int, width: int, channels: int, max_shift_px: float, n_views: int,
                 budget_bytes: int, device: str = "cpu", accumulators: int = 3) -> BatchPlan:
    """Block sizes for a memory budget: on the CPU at most :data:`CPU_PAIRS` pairs (cache-sized),
    on a GPU as many as fit.  Raises :class:`ComputeError` when not even one pair fits."""
    hp, wp, _, _ = padded_shape(height, width, max_shift_px)
    on_gpu = device != "cpu"

    def need(views: int, labels: int) -> int:
        return batched_cost_bytes(n_labels, height, width, channels, (hp, wp), views, labels, n_views, on_gpu,
                                  accumulators)

    if need(1, 1) > budget_bytes:
        raise ComputeError(f"the cost stage needs at least {need(1, 1) / 2**20:.0f} MiB for {height}x{width} px "
                           f"views ({n_labels} labels), more than its budget of {budget_bytes / 2**20:.0f} MiB")
    max_pairs = CPU_PAIRS if not on_gpu else n_views * n_labels
    best = (1, 1)
    for labels in range(1, n_labels + 1):
        for views in range(1, n_views + 1):
            if views * labels > max_pairs or need(views, labels) > budget_bytes:
                break
            # prefer more pairs, then whole label sweeps (fewer spectra per view), then fewer views
            key = (views * labels, labels)
            if key > (best[0] * best[1], best[1]):
                best = (views, labels)
    views, labels = best
    # even blocks: the same pair count with fewer, equal label blocks
    labels = math.ceil(n_labels / math.ceil(n_labels / labels))
    return BatchPlan(views, labels, (hp, wp), channels, need(views, labels))


def accumulator_count(with_mu2: bool, weighted: bool, split: bool, luminance: bool = False) -> int:
    """(L, H, W) float32 sums one worker holds: C_μ1 and the weights per half, C_μ2 and the grey C_μ1 once."""
    return (1 + int(weighted)) * (2 if split else 1) + int(with_mu2) + int(luminance)


class _Context:
    """Inputs of one cost-stage run as tensors, and the per-block computations."""

    def __init__(self, torch, device, views, values, validity, disparities, offsets, tau1, tau2,
                 alpha_mu1, alpha_mu2, squared, max_shift, tau_ssd, sample_weights, view_weights,
                 shift_method: str = "phase", with_luminance: bool = False) -> None:
        self.torch = torch
        self.device = device
        u_n, v_n, h, w, _ = views.shape
        self.uc, self.vc = u_n // 2, v_n // 2
        self.h, self.w = h, w
        self.with_mu2 = values is not None
        self.with_luminance = with_luminance
        self.has_validity = validity is not None
        # a weighted mean over the views when a weight map exists (validity, sample weights);
        # view weights alone scale each view's costs (and the normaliser) instead
        self.weighted = self.has_validity or sample_weights is not None
        self.n_colour = 4 if self.with_mu2 else 3
        self.channels = self.n_colour + (1 if self.has_validity else 0)
        self.sample_weights_np = sample_weights
        self.view_weights = view_weights or {}
        self.shift_method = shift_method
        self.separable = shift_method in _TAPS
        # separable shifts by OpenCV on the CPU, by torch slices elsewhere (the tests run the
        # torch form on the CPU too, through OPENCV_SEPARABLE_ON_CPU)
        self.opencv_shift = self.separable and device == "cpu" and OPENCV_SEPARABLE_ON_CPU
        self.max_shift = float(abs(max_shift))
        reach = _TAPS[shift_method][1] if self.separable else 2
        self.margin = int(math.ceil(abs(max_shift))) + reach + 1  # the separable kernel's reach beyond the shift
        self.disparities_np = np.asarray(disparities, np.float64)
        hp, wp, top, left = padded_shape(h, w, max_shift)
        self.padded = (hp, wp)
        self.crop = (slice(top, top + h), slice(left, left + w))
        self.pad = (left, wp - w - left, top, hp - h - top)
        self.views_np, self.values_np, self.validity_np = views, values, validity
        self.offsets = offsets
        ref = [views[self.uc, self.vc, :, :, c] for c in range(3)]
        if self.with_mu2:
            ref.append(3.0 * values[self.uc, self.vc])
        self.ref = self._tensor(np.stack(ref))  # (n_colour, H, W): R, G, B, 3 V
        self.ref_w_np = (np.asarray(validity[self.uc, self.vc], np.float32) if self.has_validity
                         else np.ones((h, w), np.float32))
        f32, c64 = torch.float32, torch.complex64
        self.ky = (2j * np.pi * torch.fft.fftfreq(hp, dtype=torch.float64)).to(c64).to(device)
        self.kx = (2j * np.pi * torch.fft.rfftfreq(wp, dtype=torch.float64)).to(c64).to(device)
        self.disparities = torch.as_tensor(np.asarray(disparities, np.float32), device=device)
        self.tau1, self.tau2, self.squared = float(tau1), float(tau2), squared
        self.tau_ssd = float(tau1 if tau_ssd is None else tau_ssd)
        # central differences of 3 x intensity = 6 x Eq. 8's half-difference gradients
        self.grad_clamp = 36.0 * self.tau2 if squared else 6.0 * self.tau2
        self.grad_scale = 1.0 / 36.0 if squared else 1.0 / 6.0
        # Eq. 6 and Eq. 9's weights (the SAD summed over RGB: mean = sum / 3), folded: a pair's
        # terms are summed as ``k_t T + k_g G`` with one of k_t, k_g equal to 1 (no multiply), and
        # each volume is multiplied by its common factor once, at the end (:func:`fold_weights`)
        self.scale1, self.k_sad, self.k_g1 = fold_weights((1 - alpha_mu1) / 3.0, alpha_mu1 * self.grad_scale)
        self.scale2, self.k_ssd, self.k_g2 = fold_weights((1 - alpha_mu2) / 9.0, alpha_mu2 * self.grad_scale)
        self.f32 = f32

    def _tensor(self, array: np.ndarray):
        return self.torch.as_tensor(np.ascontiguousarray(array, np.float32)).to(self.device)

    def prepare(self, block: list[tuple[int, int]]):
        """A block of views ready to be shifted: the rfft2 of the padded channels (R, G, B, 3 V,
        validity), (B, C, hp, wp // 2 + 1) complex64, for the phase shift; for the separable
        ones a :class:`SeparableShifter` per view on the CPU, the channels padded by reflection
        (BORDER_REFLECT_101), (B, C, H + 2m, W + 2m), on a GPU."""
        torch = self.torch
        planes = []
        for du, dv in block:
            u, v = self.uc + du, self.vc + dv
            chans = [self.views_np[u, v, :, :, c] for c in range(3)]
            if self.with_mu2:
                chans.append(3.0 * self.values_np[u, v])  # 3 V: the scale of the grey sums
            if self.has_validity:
                chans.append(self.validity_np[u, v])
            planes.append(np.stack(chans))
        if self.opencv_shift:  # padded once per view, shifted by OpenCV
            return [SeparableShifter(p, self.shift_method, self.max_shift) for p in planes]
        stack = self._tensor(np.stack(planes))
        if self.separable:
            m = self.margin
            return torch.nn.functional.pad(stack, (m, m, m, m), mode="reflect")
        padded = torch.nn.functional.pad(stack, self.pad, mode="reflect")
        return torch.fft.rfft2(padded)

    def shifted_separable(self, prepared, block: list[tuple[int, int]], labels: slice):
        """Shifted planes (B, Lb, C, H, W) by a separable kernel (``"sinc"`` or ``"cubic"``,
        :data:`depth.estimation.shift._TAPS`), view s sampled at ``l - d (du, dv)``.

        On the CPU each view's :class:`SeparableShifter` filters all its channels in one OpenCV
        call (a block of one pair is a view of OpenCV's output, no copy); on a GPU the integer
        part is a slice and the fractional part a sum of shifted slices per axis."""
        torch = self.torch
        taps = _TAPS[self.shift_method][0]
        h, w, m = self.h, self.w, self.margin
        out = []
        for b, (du, dv) in enumerate(block):
            per_label = []
            for d in self.disparities_np[labels]:
                if self.opencv_shift:
                    per_label.append(torch.from_numpy(prepared[b].shift_planes(-d * du, -d * dv)))
                    continue
                src = prepared[b]
                (fy, ky), (fx, kx) = taps(-d * du), taps(-d * dv)
                r0, c0, n = m + fy, m + fx, len(ky)
                rows = src[:, r0:r0 + h + n - 1]
                tmp = rows[..., c0:c0 + w] * float(kx[0])
                for j in range(1, n):
                    tmp.add_(rows[..., c0 + j:c0 + j + w], alpha=float(kx[j]))
                plane = tmp[:, 0:h] * float(ky[0])
                for i in range(1, n):
                    plane.add_(tmp[:, i:i + h], alpha=float(ky[i]))
                per_label.append(plane)
            out.append(per_label)
        if len(out) == 1 and len(out[0]) == 1:
            return out[0][0][None, None]
        return torch.stack([torch.stack(per_label) for per_label in out])

    def fixed_weights(self, block: list[tuple[int, int]]):
        """Per-view weights of a block that do not move with the label, (B, 1, H, W), or (for
        unweighted costs) the view weights as (B, 1, 1, 1), None when all are 1: the centre's
        validity, the sample weights (centre frame) and the view weight."""
        if not self.weighted:
            factors = [float(self.view_weights.get(o, 1.0)) for o in block]
            if all(f == 1.0 for f in factors):
                return None  # nothing to multiply by
            return self.torch.tensor(factors, device=self.device).view(-1, 1, 1, 1)
        maps = []
        for du, dv in block:
            fixed = self.ref_w_np
            if self.sample_weights_np is not None:
                fixed = fixed * self.sample_weights_np[self.uc + du, self.vc + dv]
            vw = float(self.view_weights.get((du, dv), 1.0))
            maps.append(fixed * np.float32(vw) if vw != 1.0 else fixed)
        return self._tensor(np.stack(maps))[:, None]

    def shifted(self, spectra, du, dv, labels: slice, buf: "_PairBuffers | None" = None):
        """Shifted planes (B, Lb, C, H, W) of the block for the labels: Eq. 5 with
        ``Δl = d (s_c - s)``, i.e. view s sampled at ``l - d (du, dv)``.  ``buf``: the reused
        phase ramp and shifted spectra of a block of one pair (the same products, the same bits)."""
        torch = self.torch
        disp = self.disparities[labels]
        dy = -disp[None, :] * du[:, None]  # (B, Lb)
        dx = -disp[None, :] * dv[:, None]
        ey = torch.exp(self.ky * dy[..., None].to(torch.complex64))  # (B, Lb, hp)
        ex = torch.exp(self.kx * dx[..., None].to(torch.complex64))  # (B, Lb, wr)
        phase = torch.mul(ey[..., :, None], ex[..., None, :], out=None if buf is None else buf.phase)  # (B, Lb, hp, wr)
        product = torch.mul(spectra[:, None], phase[:, :, None],
                            out=None if buf is None else buf.product)  # (B, Lb, C, hp, wr)
        del phase
        # irfft2 into a reused ``out=`` was slower (3.7 against 3.1 ms per pair with the malloc
        # tuning, 5.8 against 4.0 without): its output stays a fresh tensor
        return torch.fft.irfft2(product, s=self.padded)[..., self.crop[0], self.crop[1]]

    def _grad_terms(self, diff, lam, buf: "_PairBuffers | None" = None):
        """``λ min((∂x diff)², τ) + (1-λ) min((∂y diff)², τ)`` with ``∂`` the plain central
        difference (no 1/2: the caller folds the scales into τ and the weights), edge pixels
        replicated as OpenCV's BORDER_REFLECT does for a 3-tap kernel (Eq. 8).
        ``diff`` (..., H, W) contiguous in its last two axes; ``lam`` a float or a tensor that
        broadcasts against it.  A float λ of 0 or 1 skips the direction it weighs by zero
        (``lerp`` returns the other operand exactly there).  ``buf``: reused planes."""
        torch = self.torch
        scalar = not isinstance(lam, torch.Tensor)
        out = None
        if not (scalar and lam == 0.0):
            gx = torch.empty_like(diff) if buf is None else buf.gx
            torch.sub(diff[..., 2:], diff[..., :-2], out=gx[..., 1:-1])
            torch.sub(diff[..., 1], diff[..., 0], out=gx[..., 0])
            torch.sub(diff[..., -1], diff[..., -2], out=gx[..., -1])
            (gx.square_() if self.squared else gx.abs_()).clamp_(max=self.grad_clamp)
            out = gx
        if not (scalar and lam == 1.0):
            gy = torch.empty_like(diff) if buf is None else buf.gy
            torch.sub(diff[..., 2:, :], diff[..., :-2, :], out=gy[..., 1:-1, :])
            torch.sub(diff[..., 1, :], diff[..., 0, :], out=gy[..., 0, :])
            torch.sub(diff[..., -1, :], diff[..., -2, :], out=gy[..., -1, :])
            (gy.square_() if self.squared else gy.abs_()).clamp_(max=self.grad_clamp)
            out = gy if out is None else torch.lerp(gy, out, lam, out=out)
        return out

    def pair_costs(self, planes, lam, fixed, buf: "_PairBuffers | None" = None):
        """C_μ1 and C_μ2 terms (Eq. 6, 9) of every pair of a block, weighted.

        ``planes`` (B, Lb, C, H, W), ``lam`` (B, 1, 1, 1) or a float (a block of one view),
        ``fixed`` from :meth:`fixed_weights`, ``buf`` reused planes (a block of one pair).
        Returns (cost1, cost2 or None, lum or None, weight or None, factor or None): the costs (B, Lb, H, W)
        (``lum``: C_μ1 on the grey image, when asked for)
        before Eq. 6 and 9's common factors (``scale1``, ``scale2``, applied to the summed
        volumes), the weight (B, Lb, H, W; the view's validity at ``l + Δl`` times ``fixed``),
        whose sum over the views normalises them, and the factor that multiplies each cost as it
        is summed (the weight; for unweighted costs the view weights, broadcastable).  Channel 3 of the planes is 3 V (see :meth:`prepare`),
        so that the grey image's differences (sums of three channels) and V's share one scale:
        central differences of ``3 × intensity`` are 6x the half-difference gradients of
        Eq. 8, hence ``τ2`` becomes ``36 τ2`` (``6 τ2`` for absolute gradients) and the weights
        carry ``1/36`` (``1/6``).  The differences are held as ``[R, G, B, (3 V), 3 grey]``,
        so that the gradients of the last one or two are one operation."""
        torch = self.torch
        b, lb = planes.shape[:2]
        nc = self.n_colour
        diff = (torch.empty((b, lb, nc + 1, self.h, self.w), dtype=self.f32, device=planes.device)
                if buf is None else buf.diff)
        torch.sub(planes[:, :, :nc], self.ref, out=diff[:, :, :nc])  # I_s(l + Δl) - I_c(l)
        # the grey sum as two adds (a reduction over a dim of 3 is slower)
        grey = torch.add(diff[:, :, 0], diff[:, :, 1], out=diff[:, :, nc]).add_(diff[:, :, 2])  # 3 x grey difference
        grads = self._grad_terms(diff[:, :, 3:], lam if not isinstance(lam, torch.Tensor) else lam[..., None], buf)
        del grey
        sad = diff[:, :, :3].abs_()  # Eq. 7 x 3 (after the grey sum: abs_ is in place)
        cost1 = torch.add(sad[:, :, 0], sad[:, :, 1], out=None if buf is None else buf.cost1).add_(sad[:, :, 2])
        _weighted_sum(cost1.clamp_(max=3.0 * self.tau1), self.k_sad, grads[:, :, -1], self.k_g1)
        lum = None
        if self.with_luminance:  # Eq. 6 with the grey image's difference in place of RGB's SAD
            lum = _weighted_sum(diff[:, :, nc].abs_().clamp_(max=3.0 * self.tau1), self.k_sad, grads[:, :, -1],
                                self.k_g1)
        cost2 = None
        if self.with_mu2:
            cost2 = diff[:, :, 3].square_().clamp_(max=9.0 * self.tau_ssd)  # Eq. 10 x 9
            _weighted_sum(cost2, self.k_ssd, grads[:, :, 0], self.k_g2)
        weight = None
        if self.weighted:
            weight = (torch.clamp(planes[:, :, -1], 0.0, 1.0, out=None if buf is None else buf.weight).mul_(fixed)
                      if self.has_validity else fixed.expand(b, lb, -1, -1))
        factor = weight if weight is not None else fixed  # view weights of unweighted costs (or None)
        return cost1, cost2, lum, weight, factor


class _PairBuffers:
    """One CPU worker's scratch planes for blocks of one (view, label) pair, reused for every
    pair: the phase ramp and the shifted spectra (phase shift), the
    differences ``[R, G, B, (3 V), 3 grey]`` against the centre, the x and y gradient terms of
    ``[(3 V), 3 grey]``, C_μ1 and the weight."""

    def __init__(self, torch, ctx: "_Context") -> None:
        h, w, f32 = ctx.h, ctx.w, torch.float32
        if not ctx.separable:
            hp, wp = ctx.padded
            self.phase = torch.empty((1, 1, hp, wp // 2 + 1), dtype=torch.complex64)
            self.product = torch.empty((1, 1, ctx.channels, hp, wp // 2 + 1), dtype=torch.complex64)
        n_diff = ctx.n_colour + 1
        self.diff = torch.empty((1, 1, n_diff, h, w), dtype=f32)
        self.gx = torch.empty((1, 1, n_diff - 3, h, w), dtype=f32)
        self.gy = torch.empty((1, 1, n_diff - 3, h, w), dtype=f32)
        self.cost1 = torch.empty((1, 1, h, w), dtype=f32)
        self.weight = torch.empty((1, 1, h, w), dtype=f32) if ctx.has_validity else None  # only the validity's


class _Accumulators:
    """One worker's sums: C_μ1 and the weights per half of the views (two halves when the
    split labels are asked for, else one), C_μ2 and the grey image's C_μ1 (when asked for) over
    all views."""

    def __init__(self, torch, shape, device, with_mu2: bool, weighted: bool, with_luminance: bool = False) -> None:
        self._new = lambda: torch.zeros(shape, dtype=torch.float32, device=device)
        self.weighted = weighted
        self.cost1: dict[int, object] = {}
        self.weight: dict[int, object] = {}
        self.cost2 = self._new() if with_mu2 else None
        self.lum = self._new() if with_luminance else None

    def add(self, half: int, labels: slice, cost1, cost2, lum, weight, factor) -> None:
        """Sum a block's costs (B, Lb, H, W), each times ``factor`` (None: 1), and weights."""
        if half not in self.cost1:
            self.cost1[half] = self._new()
            if self.weighted:
                self.weight[half] = self._new()
        one = cost1.shape[0] == 1  # a block of one view: no sum over the views to make
        for acc, cost in ((self.cost1[half], cost1), (self.cost2, cost2), (self.lum, lum)):
            if cost is None:
                continue
            target = acc[labels]
            if factor is None:
                target += cost[0] if one else cost.sum(dim=0)
            elif one:
                target.addcmul_(cost[0], factor[0])  # the product and the sum in one pass
            else:
                target += cost.mul_(factor).sum(dim=0)  # blocks of several pairs: fresh tensors, no reuse
        if weight is not None:
            self.weight[half][labels] += weight[0] if one else weight.sum(dim=0)


def fold_weights(k_term: float, k_grad: float) -> tuple[float, float, float]:
    """``(scale, k_t, k_g)`` with ``k_term T + k_grad G = scale (k_t T + k_g G)`` and one of
    ``k_t``, ``k_g`` equal to 1 (both 0 when both weights are)."""
    if k_term != 0.0:
        return k_term, 1.0, k_grad / k_term
    if k_grad != 0.0:
        return k_grad, 0.0, 1.0
    return 0.0, 0.0, 0.0


def _weighted_sum(term, k_term: float, grad, k_grad: float):
    """``term <- k_term term + k_grad grad`` in place (a factor of 1 costs no pass)."""
    if k_term != 1.0:
        term.mul_(k_term)
    if k_grad != 0.0:
        term.add_(grad, alpha=k_grad)
    return term


def _accumulate_block(ctx: _Context, block: list[tuple[int, int]], half: int, n_labels: int,
                      labels_per_block: int, acc: _Accumulators, buffers: _PairBuffers | None = None) -> None:
    """Add the costs (and weights) of one block of views, all labels, to ``acc`` (through
    ``buffers``' reused planes when the block is one pair on the CPU)."""
    torch = ctx.torch
    prepared = ctx.prepare(block)
    fixed = ctx.fixed_weights(block)
    du = torch.tensor([float(a) for a, _ in block], device=ctx.device)
    dv = torch.tensor([float(b) for _, b in block], device=ctx.device)
    lam = (direction_weight(*block[0]) if len(block) == 1  # a float: an axis view skips a gradient direction
           else torch.tensor([direction_weight(a, b) for a, b in block], device=ctx.device).view(-1, 1, 1, 1))
    for k0 in range(0, n_labels, labels_per_block):
        labels = slice(k0, min(k0 + labels_per_block, n_labels))
        planes = (ctx.shifted_separable(prepared, block, labels) if ctx.separable
                  else ctx.shifted(prepared, du, dv, labels, buffers))
        cost1, cost2, lum, weight, factor = ctx.pair_costs(planes, lam, fixed, buffers)
        del planes
        acc.add(half, labels, cost1, cost2, lum, weight, factor)


def build_cost_volumes_batched(
    views: np.ndarray,
    values: np.ndarray | None,
    disparities: np.ndarray,
    *,
    tau1: float = 0.5,
    tau2: float = 0.5,
    window_radius: int = 0,
    alpha_mu1: float = 0.5,
    alpha_mu2: float = 0.8,
    view_offsets: Iterable[tuple[int, int]] | None = None,
    with_mu2: bool = True,
    gradient_norm: str = "squared",
    validity: np.ndarray | None = None,
    tau_ssd: float | None = None,
    sample_weights: np.ndarray | None = None,
    view_weights: dict[tuple[int, int], float] | None = None,
    split_labels: dict | None = None,
    shift_method: str = "phase",
    device: str = "cpu",
    threads: int | None = None,
    budget_bytes: int = 256 * 2**20,
    plan: BatchPlan | None = None,
    progress: Callable[[int, int], None] | None = None,
    luminance: dict | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """``C_μ1`` (Eq. 6) and ``C_μ2`` (Eq. 9), each (L, H, W) float32, computed in batches.

    The parameters and the result are those of :func:`depth.estimation.cost.build_cost_volumes`
    with the phase or the cubic shift (equal to float32 rounding; ``split_labels`` uses the even- and
    odd-numbered views as the two halves), plus ``device`` (``"cpu"`` or ``"cuda"``, see
    :func:`resolve_device`), ``threads`` (CPU worker threads over the view blocks, each running
    torch single-threaded; default all cores), ``budget_bytes`` (peak memory of the stage, see
    :func:`plan_batches`) or an explicit ``plan``.  ``luminance``: a dict that receives, as
    ``"c_mu1"``, C_μ1 with the grey image's truncated difference in place of the RGB SAD of Eq. 7
    (the same gradient term, weights and normalisation; from the same shifted planes, one more
    (L, H, W) sum), for a refinement that should not see per-view colour artefacts (a lenslet
    decoder's demosaicing).
    """
    import torch

    from depth.estimation.cost import check_cost_inputs, fill_blind_pixels, half_labels

    if shift_method not in BATCHED_SHIFTS:
        raise ValueError(f"the batched cost stage shifts by {' or '.join(BATCHED_SHIFTS)}, got {shift_method!r}")

    views, offsets = check_cost_inputs(views, view_offsets, gradient_norm, (alpha_mu1, alpha_mu2))
    u_n, v_n, h, w, _ = views.shape
    uc, vc = u_n // 2, v_n // 2
    for name, array in (("validity", validity), ("sample_weights", sample_weights)):
        if array is not None and np.shape(array) != views.shape[:4]:
            raise ValueError(f"{name} must have shape {views.shape[:4]}, got {np.shape(array)}")
    if validity is not None:
        validity = np.clip(np.asarray(validity, np.float32), 0.0, 1.0)
    if sample_weights is not None:
        sample_weights = np.clip(np.asarray(sample_weights, np.float32), 0.0, 1.0)
    values = np.asarray(values, np.float32) if with_mu2 else None
    disparities = np.asarray(disparities, np.float64)
    n_labels = disparities.size
    max_shift = float(np.abs(disparities).max()) * max(uc, vc, 1)
    channels = (4 if with_mu2 else 3) + (1 if validity is not None else 0)
    split = split_labels is not None and len(offsets) >= 2
    if plan is None:
        plan = plan_batches(n_labels, h, w, channels, max_shift, len(offsets), budget_bytes, device,
                            accumulator_count(with_mu2, validity is not None or sample_weights is not None, split,
                                              luminance is not None))
    n_workers = 1 if device != "cpu" else max(1, min(int(threads or os.cpu_count() or 1), len(offsets)))
    halves = [offsets[0::2], offsets[1::2]] if split else [offsets]
    vb, lb = plan.views_per_block, plan.labels_per_block
    blocks = [(half, part[i:i + vb]) for half, part in enumerate(halves) for i in range(0, len(part), vb)]
    threads_set = contextlib.ExitStack()
    if device == "cpu":
        # one torch (and OpenCV) thread per worker: the workers' ops release the GIL and run side
        # by side (torch's own OpenMP threads on cache-sized blocks were 2-5x slower on a loaded machine)
        threads_set.enter_context(library_threads(torch_threads=1, opencv_threads=1))
    done = [0]
    lock = threading.Lock()
    try:
        with torch.inference_mode():
            ctx = _Context(torch, device, views, values, validity, disparities, offsets, tau1, tau2, alpha_mu1,
                           alpha_mu2, gradient_norm == "squared", max_shift, tau_ssd, sample_weights, view_weights,
                           shift_method, luminance is not None)

            def accumulate(my_blocks) -> _Accumulators:
                with torch.inference_mode():
                    acc = _Accumulators(torch, (n_labels, h, w), device, with_mu2, ctx.weighted, ctx.with_luminance)
                    buffers = _PairBuffers(torch, ctx) if device == "cpu" and vb == 1 and lb == 1 else None
                    for half, block in my_blocks:
                        _accumulate_block(ctx, block, half, n_labels, lb, acc, buffers)
                        if progress is not None:
                            with lock:
                                done[0] += len(block)
                                progress(done[0], len(offsets))
                    return acc

            if n_workers == 1:
                parts = [accumulate(blocks)]
            else:
                with ThreadPoolExecutor(n_workers) as pool:
                    parts = list(pool.map(accumulate, [blocks[i::n_workers] for i in range(n_workers)]))
            cost1 = {half: sum(p.cost1[half] for p in parts if half in p.cost1) for half in range(len(halves))}
            weight = ({half: sum(p.weight[half] for p in parts if half in p.weight) for half in range(len(halves))}
                      if ctx.weighted else None)
            cost2 = sum(p.cost2 for p in parts) if with_mu2 else None
            lum = sum(p.lum for p in parts) if ctx.with_luminance else None
            del parts
            for half in cost1:  # Eq. 6 and 9's common factors (see _Context)
                cost1[half].mul_(ctx.scale1)
            if cost2 is not None:
                cost2.mul_(ctx.scale2)
            if lum is not None:
                lum.mul_(ctx.scale1)
            as_np = (lambda t: t.cpu().numpy())
            if split:
                for key, half in (("a", 0), ("b", 1)):
                    split_labels[key] = half_labels(as_np(cost1[half]), as_np(weight[half]) if weight else None)
            c_mu1 = cost1[0] + cost1[1] if split else cost1[0]
            w_sum = (weight[0] + weight[1] if split else weight[0]) if weight else None
            volumes = [c_mu1] + ([cost2] if with_mu2 else []) + ([lum] if lum is not None else [])
            if w_sum is not None:  # the weighted mean over the views; 0 where no view sees the pixel
                unseen = w_sum < 1e-6
                w_sum.clamp_(min=1e-6)
                for vol in volumes:
                    vol.div_(w_sum).masked_fill_(unseen, 0.0)
            else:
                total = sum(float((view_weights or {}).get(o, 1.0)) for o in offsets)
                for vol in volumes:
                    vol.mul_(1.0 / max(total, 1e-12))
            out = [as_np(vol) for vol in volumes]
            blind = as_np(unseen.all(dim=0)) if w_sum is not None else None
    finally:
        threads_set.close()
    if blind is not None:
        fill_blind_pixels(out, blind, tau1)
    for vol in out:
        for k in range(n_labels):
            vol[k] = window_mean(vol[k], window_radius)
    if luminance is not None:
        luminance["c_mu1"] = out[-1]
    return out[0], (out[1] if with_mu2 else None)
