"""Sub-pixel image shifts: the phase-shift theorem (Eq. 5 of Ko et al. 2018) and interpolation.

Both functions return ``I'(y, x) = I(y + dy, x + dx)`` (Eq. 5's ``I(x + Δx)``): the content of
the image moves by ``(-dy, -dx)``.  With the HCI disparity convention (a centre-view point at
``p`` appears in view ``s`` at ``p - d (s - s_c)``), sampling view ``s`` at ``p + d (s_c - s)``
brings it into register with the centre view, which is the ``Δl = d κ (s_c - s)`` of Eq. 7.

* :func:`phase_shift` / :class:`PhaseShifter` - Eq. 5: multiply the spectrum by
  ``exp(2πi (ky dy / H + kx dx / W))`` and invert.  The image is first padded by reflection to an
  FFT-friendly size (a 5-smooth number, :func:`padded_shape`) with a margin larger than the shift, so the
  circular wrap of the DFT does not drag the opposite border in.  ``PhaseShifter`` keeps a view's
  spectrum so that the many shifts of one view (one per disparity label) cost one inverse FFT
  each.
* :func:`interp_shift` - the faster option: OpenCV's ``warpAffine`` with a pure translation,
  bilinear or bicubic, reflected borders.
* :class:`SeparableShifter` / :func:`sinc_shift` - a translation moves every pixel by the same
  amount, so an interpolating kernel is one pair of 1-D filters per shift: the integer part of
  the shift by slicing, the fractional part by a short separable kernel, all channels of an
  image in one ``cv2.sepFilter2D`` call.  Two kernels: ``"sinc"``, an 8-tap Lanczos
  (windowed-sinc, a = 4) approximation of Eq. 5's band-limited shift at a small fraction of
  an inverse FFT's cost (on texture band-limited to a quarter of the sampling rate it is as
  close to the exact shift as the padded phase shift; ``tests/depth/test_shift.py``), and ``"cubic"``, Keys' bicubic kernel (A = -0.75) at the exact
  coordinate as ``cv2.warpAffine`` uses it.

``depth.bench.accuracy`` / the tests measure how far apart the two are and what each costs.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import scipy.fft

__all__ = ["PhaseShifter", "padded_shape", "phase_shift", "interp_shift", "SHIFT_METHODS", "make_shifter",
           "SeparableShifter", "sinc_shift", "sinc_taps", "cubic_taps", "SINC_HALF_WIDTH"]

SHIFT_METHODS = ("phase", "sinc", "cubic", "linear")
#: Half-width ``a`` of the Lanczos kernel of the ``"sinc"`` shift (2a taps).
SINC_HALF_WIDTH = 4


def _as_stack(image: np.ndarray) -> tuple[np.ndarray, bool]:
    """(C, H, W) float32 view of an (H, W) or (H, W, C) image, and whether it was 2-D."""
    image = np.asarray(image, dtype=np.float32)
    if image.ndim == 2:
        return image[None], True
    if image.ndim == 3:
        return np.moveaxis(image, -1, 0), False
    raise ValueError(f"image must be (H, W) or (H, W, C), got shape {image.shape}")


def _from_stack(stack: np.ndarray, was_2d: bool) -> np.ndarray:
    return stack[0] if was_2d else np.ascontiguousarray(np.moveaxis(stack, 0, -1))


def _smooth_size(n: int) -> int:
    """Smallest 5-smooth number (2^a 3^b 5^c) >= ``n``: the sizes both pocketfft and MKL do fastest
    (measured on 380² views: a 400² transform takes about half as long as a 396² = 2²·3²·11 one
    in MKL)."""
    best = 1 << max(int(n - 1).bit_length(), 0)
    p5 = 1
    while p5 < 2 * n:
        p35 = p5
        while p35 < 2 * n:
            size = p35
            while size < n:
                size *= 2
            best = min(best, size)
            p35 *= 3
        p5 *= 5
    return best


def padded_shape(h: int, w: int, max_shift_px: float) -> tuple[int, int, int, int]:
    """FFT size (hp, wp) and top/left offsets of the image inside it for shifts up to ``max_shift_px``.

    The margin (``ceil(max_shift) + 4`` px each side, filled by reflection) keeps the DFT's
    circular wrap away from the image; sizes are rounded up to 5-smooth numbers.  Shared by
    :class:`PhaseShifter` and the batched cost stage (:mod:`depth.estimation.cost_batched`), so
    the two compute the same shifts.
    """
    margin = int(math.ceil(abs(max_shift_px))) + 4
    hp, wp = _smooth_size(h + 2 * margin), _smooth_size(w + 2 * margin)
    return hp, wp, (hp - h) // 2, (wp - w) // 2


class PhaseShifter:
    """Phase-shift (Eq. 5) one image by many sub-pixel offsets, reusing its spectrum.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, C)
        The image to shift (converted to float32).
    max_shift_px : float
        Largest ``|dy|`` or ``|dx|`` that will be asked for; sets the reflected margin.
    workers : int
        Threads for ``scipy.fft``.
    """

    def __init__(self, image: np.ndarray, max_shift_px: float = 4.0, workers: int = 1) -> None:
        stack, self._was_2d = _as_stack(image)
        _, h, w = stack.shape
        self.shape = (h, w)
        hp, wp, top, left = padded_shape(h, w, max_shift_px)
        self._crop = (slice(top, top + h), slice(left, left + w))
        padded = np.pad(stack, ((0, 0), (top, hp - h - top), (left, wp - w - left)), mode="reflect")
        self._padded_shape = (hp, wp)
        self._workers = workers
        self._spectrum = scipy.fft.rfft2(padded.astype(np.float32, copy=False), workers=workers)  # complex64
        self._ky = (2j * np.pi * np.fft.fftfreq(hp)).astype(np.complex64)
        self._kx = (2j * np.pi * np.fft.rfftfreq(wp)).astype(np.complex64)

    def shift_planes(self, dy: float, dx: float) -> np.ndarray:
        """``I(y + dy, x + dx)`` as channel planes (C, H, W), float32 (pixels)."""
        phase = np.exp(self._ky * np.float32(dy))[:, None] * np.exp(self._kx * np.float32(dx))[None, :]
        out = scipy.fft.irfft2(self._spectrum * phase, s=self._padded_shape, workers=self._workers)
        return out[:, self._crop[0], self._crop[1]]

    def shift(self, dy: float, dx: float) -> np.ndarray:
        """``I(y + dy, x + dx)`` in the input's layout, float32 (pixels)."""
        return _from_stack(self.shift_planes(dy, dx), self._was_2d)


def phase_shift(image: np.ndarray, dy: float, dx: float) -> np.ndarray:
    """Shift by the phase-shift theorem (Eq. 5): returns ``I(y + dy, x + dx)``, float32.

    ``image`` is (H, W) or (H, W, C); ``dy``, ``dx`` in pixels (any real values).
    """
    return PhaseShifter(image, max(abs(dy), abs(dx))).shift(dy, dx)


def interp_shift(image: np.ndarray, dy: float, dx: float, order: str = "cubic") -> np.ndarray:
    """Shift by interpolation (OpenCV ``warpAffine``): returns ``I(y + dy, x + dx)``, float32.

    ``order`` is ``"linear"`` or ``"cubic"``; borders are reflected (as in :func:`phase_shift`).
    """
    flags = {"linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}
    if order not in flags:
        raise ValueError(f"order must be 'linear' or 'cubic', got {order!r}")
    image = np.asarray(image, dtype=np.float32)
    if image.ndim not in (2, 3):
        raise ValueError(f"image must be (H, W) or (H, W, C), got shape {image.shape}")
    h, w = image.shape[:2]
    # warpAffine with WARP_INVERSE_MAP: dst(x, y) = src(M @ (x, y, 1)).
    matrix = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]], dtype=np.float64)
    if image.ndim == 3 and image.shape[2] > 4:  # OpenCV handles at most 4 channels per call
        return np.stack([interp_shift(image[..., c], dy, dx, order) for c in range(image.shape[2])], -1)
    out = cv2.warpAffine(image, matrix, (w, h), flags=flags[order] | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_REFLECT_101)
    return out.reshape(image.shape)


def sinc_taps(shift_px: float, half_width: int = SINC_HALF_WIDTH) -> tuple[int, np.ndarray]:
    """First offset and the ``2 a`` Lanczos weights of a shift: ``I(x + shift)`` is
    ``sum_j w_j I[x + first + j]``.

    ``w_j ∝ sinc(j' - f) sinc((j' - f) / a)`` for ``j' = j + 1 - a``, ``f`` the fractional
    part of the shift, normalised to sum 1 (a constant image stays constant); an integer
    shift is the plain sample (all other weights vanish)."""
    base = math.floor(shift_px)
    frac = shift_px - base
    x = np.arange(1 - half_width, half_width + 1, dtype=np.float64) - frac
    weights = np.sinc(x) * np.sinc(x / half_width)
    return base + 1 - half_width, (weights / weights.sum()).astype(np.float32)


def cubic_taps(shift_px: float) -> tuple[int, np.ndarray]:
    """First offset and the four bicubic weights of a shift, as ``cv2.warpAffine`` uses them.

    OpenCV 5 interpolates at the exact (floating-point) coordinate with Keys' kernel
    (A = -0.75, ``interpolateCubic``); measured: its output moves with shifts of 1e-6 px, and
    agrees with an exact Keys interpolation to 2e-7.  ``I(x + shift)`` is
    ``sum_j w_j I[x + first + j]``."""
    offset = math.floor(shift_px)
    x, a = shift_px - offset, -0.75
    c0 = ((a * (x + 1) - 5 * a) * (x + 1) + 8 * a) * (x + 1) - 4 * a
    c1 = ((a + 2) * x - (a + 3)) * x * x + 1
    c2 = ((a + 2) * (1 - x) - (a + 3)) * (1 - x) * (1 - x) + 1
    return offset - 1, np.array([c0, c1, c2, 1.0 - c0 - c1 - c2], np.float32)


#: Taps functions and their (left, right) reach in pixels beyond the shift's integer part.
_TAPS = {"sinc": (sinc_taps, SINC_HALF_WIDTH), "cubic": (cubic_taps, 2)}


class SeparableShifter:
    """Shift the channels of an image by many translations with a separable kernel.

    The planes are padded by reflection once (``BORDER_REFLECT_101``, as the phase shift's
    padding) and stacked into one tall image; each shift slices its integer part and filters
    the whole stack with one ``cv2.sepFilter2D`` call (the rows of neighbouring planes are
    never reached: the margin exceeds the kernel's reach).

    Parameters
    ----------
    planes : ndarray (C, H, W)
        Channel planes (converted to float32).
    method : {"sinc", "cubic"}
        The kernel (module docstring).
    max_shift_px : float
        Largest ``|dy|`` or ``|dx|`` that will be asked for.
    """

    def __init__(self, planes: np.ndarray, method: str = "sinc", max_shift_px: float = 4.0) -> None:
        if method not in _TAPS:
            raise ValueError(f"separable shift method must be one of {tuple(_TAPS)}, got {method!r}")
        planes = np.asarray(planes, np.float32)
        if planes.ndim != 3:
            raise ValueError(f"planes must be (C, H, W), got shape {planes.shape}")
        self._taps, reach = _TAPS[method]
        c, h, w = planes.shape
        self.shape = (c, h, w)
        self._margin = m = int(math.ceil(abs(max_shift_px))) + reach + 1
        self._tall = np.concatenate([cv2.copyMakeBorder(p, m, m, m, m, cv2.BORDER_REFLECT_101) for p in planes])
        self._pitch = h + 2 * m  # rows per plane in the tall image
        self._width = 2 * reach  # taps per axis

    def shift_planes(self, dy: float, dx: float) -> np.ndarray:
        """``I(y + dy, x + dx)`` as channel planes (C, H, W), float32 (a strided view)."""
        c, h, w = self.shape
        fy, ky = self._taps(dy)
        fx, kx = self._taps(dx)
        r0, c0 = self._margin + fy, self._margin + fx
        sub = self._tall[r0:(c - 1) * self._pitch + r0 + h + self._width - 1, c0:c0 + w + self._width - 1]
        out = cv2.sepFilter2D(sub, cv2.CV_32F, kx, ky, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT)
        row = out.strides[0]
        return np.lib.stride_tricks.as_strided(out, (c, h, w), (self._pitch * row, row, out.strides[1]))

    def shift(self, dy: float, dx: float) -> np.ndarray:
        """The shifted planes, contiguous (C, H, W) float32."""
        return np.ascontiguousarray(self.shift_planes(dy, dx))


def sinc_shift(image: np.ndarray, dy: float, dx: float) -> np.ndarray:
    """Shift by the separable 8-tap Lanczos kernel: returns ``I(y + dy, x + dx)``, float32.

    ``image`` is (H, W) or (H, W, C); borders are reflected (as in :func:`phase_shift`)."""
    stack, was_2d = _as_stack(image)
    return _from_stack(SeparableShifter(stack, "sinc", max(abs(dy), abs(dx))).shift(dy, dx), was_2d)


class _SincShifter:
    """Same interface as :class:`PhaseShifter`, shifting by the separable Lanczos kernel."""

    def __init__(self, image: np.ndarray, max_shift_px: float) -> None:
        stack, self._was_2d = _as_stack(image)
        self._shifter = SeparableShifter(stack, "sinc", max_shift_px)

    def shift_planes(self, dy: float, dx: float) -> np.ndarray:
        return self._shifter.shift(dy, dx)

    def shift(self, dy: float, dx: float) -> np.ndarray:
        return _from_stack(self._shifter.shift(dy, dx), self._was_2d)


class _InterpShifter:
    """Same interface as :class:`PhaseShifter`, shifting by interpolation."""

    def __init__(self, image: np.ndarray, order: str) -> None:
        stack, self._was_2d = _as_stack(image)
        self._planes = [np.ascontiguousarray(p) for p in stack]
        self._order = order

    def shift_planes(self, dy: float, dx: float) -> np.ndarray:
        return np.stack([interp_shift(p, dy, dx, self._order) for p in self._planes])

    def shift(self, dy: float, dx: float) -> np.ndarray:
        return _from_stack(self.shift_planes(dy, dx), self._was_2d)


def make_shifter(image: np.ndarray, method: str = "phase", max_shift_px: float = 4.0,
                 workers: int = 1) -> PhaseShifter | _SincShifter | _InterpShifter:
    """An object with ``.shift(dy, dx)`` for ``method`` in :data:`SHIFT_METHODS`."""
    if method == "phase":
        return PhaseShifter(image, max_shift_px, workers)
    if method == "sinc":
        return _SincShifter(image, max_shift_px)
    if method in ("cubic", "linear"):
        return _InterpShifter(image, method)
    raise ValueError(f"shift method must be one of {SHIFT_METHODS}, got {method!r}")
