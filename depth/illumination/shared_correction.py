"""The CGAN's illumination correction of the centre view, applied to every view (issue 11).

The paper (Ko et al. 2018, Sec. 3.1-3.2) matches CGAN-normalised views so that depth becomes
insensitive to directional light.  Run on every view, the shipped gain-field generator
(:class:`depth.illumination.cgan.UNetGenerator`, ``exp(a) * (x_n + eps)^exp(b) - eps``) costs
depth: its tone exponent ``exp(b)`` (far below 1 on the linear light-field views, which it maps
towards the gamma-encoded references) compresses each view's texture, and its fields follow each
view's own shading and texture, so the views no longer differ only by their parallax
(``assets/docs/illumination.md``, *Does the CGAN help depth?*).

This method runs the generator once, on the centre view, and applies that view's correction to
every view - one pointwise function of position and intensity, the same for all views, so a
sub-pixel shift between two views passes through it up to the shift of the field itself, which is
smooth.  ``correction`` (:data:`CORRECTIONS`):

* ``"gain"`` - ``g * x`` with ``g = exp(a)``: the gain field alone (texture amplitude untouched);
* ``"tone"`` - the generator's whole correction ``exp(a) * (s x + eps)^exp(b) - eps`` with the centre
  view's exposure factor ``s`` (the centre view's output is the generator's output);
* ``"ratio"`` - ``g * x`` with ``g`` the generator's own brightness ratio on the centre view,
  ``output / (s x)``, low-passed in log (it holds the inverse of the centre view's texture, so it
  needs ``sigma_px`` > 0).

``sigma_px`` > 0 low-passes the field(s) with a Gaussian (log domain) first, leaving only
illumination-scale structure: the generator's fields are smoothed by only one binomial pass (sigma
1 px), so unsmoothed they carry the centre view's furrow-scale texture, which a shared field would
imprint on every view at the same pixels (a pull towards disparity 0).  A gain ``g`` is divided by
its maximum where that exceeds 1 (a global factor, which matching ignores), so no sample is clipped
that was not; with ``keep_levels`` (default) samples that are clipped (peak >= ``SATURATION_LEVEL``)
or black (<= ``BLACK_LEVEL``, :mod:`depth.estimation.photometric`) keep their value and no other
sample is made black: the matching recognises both by their level (saturation weights, the
choice of the shift, view exclusion), and a dimmed clipped sample would pass for a valid one.
The defaults (:data:`DEFAULT_CORRECTION`, :data:`DEFAULT_SIGMA_PX`) were chosen on the tuned set of
issue 10's paired-lighting benchmark only (``assets/docs/reports/bench_normalise.md``).

``return_centre_pass=True`` also returns the generator's pass on the centre view
(:class:`depth.illumination.cgan.SingleViewPass`): the depth pipeline hands it to its guide stage,
so the chain (``normalise="cgan_shared"``, ``guide="cgan"``) runs the generator once, not twice.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from depth.illumination.cgan import (SINGLE_VIEW_THREADS, SingleViewPass, apply_gain_fields, cached_generator,
                                     exposure_scale, torch_threads)
from depth.estimation.channels import channel_max
from depth.illumination.decomposition import check_views

__all__ = ["CORRECTIONS", "DEFAULT_CORRECTION", "DEFAULT_SIGMA_PX", "centre_correction", "apply_shared_correction",
           "cgan_shared_views"]

#: What of the centre view's correction every view receives (see the module docstring).
CORRECTIONS = ("gain", "tone", "ratio")
#: Chosen on the tuned set of issue 10's paired-lighting benchmark (``bench_normalise.md``).
DEFAULT_CORRECTION = "gain"
#: Gaussian low-pass (px) of the shared field before it is applied; chosen with the correction.
DEFAULT_SIGMA_PX = 8.0
_EPS = 1e-3  # the gain head's eps (``depth.illumination.cgan._GAIN_EPS``)


def centre_correction(view: np.ndarray, weights: str | os.PathLike | None = None) -> dict[str, Any]:
    """The generator's correction of one view (H, W, 3) float32 in [0, 1].

    Returns ``log_gain`` ``a`` and ``log_exponent`` ``b`` (H, W, 3) float32, the exposure factor
    ``scale`` (the view's mean brought to the generator's reference mean), ``output`` (H, W, 3) in
    [0, 1], the generator's output of the view, bit-identical to :func:`depth.illumination.cgan.cgan_views`,
    and ``pass``, that output as a :class:`depth.illumination.cgan.SingleViewPass`.

    Raises
    ------
    depth.illumination.cgan.CGANWeightsError
        A missing or unusable weights file, or a generator without the gain head.
    """
    import torch

    from depth.illumination.cgan import CGANWeightsError

    model = cached_generator(weights)
    if model.config.output != "gain":
        raise CGANWeightsError(f"normalise 'cgan_shared' needs a gain-field generator (output 'gain'); "
                               f"{weights or 'the bundled generator'} has the {model.config.output!r} head")
    view = np.ascontiguousarray(view, dtype=np.float32)
    if view.ndim != 3 or view.shape[-1] != 3:
        raise ValueError(f"cgan_shared: the centre view must be (H, W, 3), got shape {view.shape}")
    if not np.isfinite(view).all():
        raise ValueError("cgan_shared: the centre view holds NaN or infinite samples")
    model.eval()
    with torch.no_grad(), torch_threads(SINGLE_VIEW_THREADS):  # the same bits on every machine
        x = torch.from_numpy(view[None]).permute(0, 3, 1, 2) * 2.0 - 1.0
        log_gain, log_exponent = model.fields(x)
        scale = exposure_scale(x)
        y = apply_gain_fields(x, log_gain, log_exponent, scale)
        output = ((y + 1.0) * 0.5).clamp(0, 1).permute(0, 2, 3, 1).numpy()[0]
    return {"log_gain": log_gain[0].permute(1, 2, 0).numpy(), "log_exponent": log_exponent[0].permute(1, 2, 0).numpy(),
            "scale": float(scale.reshape(())), "output": output,
            "pass": SingleViewPass(model, view.copy(), output)}


def _low_pass(field: np.ndarray, sigma_px: float) -> np.ndarray:
    if sigma_px <= 0:
        return np.asarray(field, np.float64)
    from scipy import ndimage

    return ndimage.gaussian_filter(np.asarray(field, np.float64), (sigma_px, sigma_px, 0), mode="reflect")


def _check_options(correction: str, sigma_px: float) -> None:
    """One-line errors for the method's options (``correction``, ``sigma_px``)."""
    if correction not in CORRECTIONS:
        raise ValueError(f"cgan_shared correction must be one of {CORRECTIONS}, got {correction!r}")
    if isinstance(sigma_px, bool) or not isinstance(sigma_px, (int, float)) or not sigma_px >= 0:
        raise ValueError(f"cgan_shared sigma_px must be a number >= 0, got {sigma_px!r}")
    if correction == "ratio" and sigma_px == 0:
        raise ValueError("cgan_shared correction 'ratio' needs sigma_px > 0 (the ratio holds the centre view's texture)")


def apply_shared_correction(views: np.ndarray, fields: dict[str, Any], centre_view: np.ndarray,
                            correction: str = DEFAULT_CORRECTION, sigma_px: float = DEFAULT_SIGMA_PX,
                            keep_levels: bool = True) -> np.ndarray:
    """Apply one view's correction ``fields`` (:func:`centre_correction` of ``centre_view``) to
    ``views`` (N, H, W, 3) in [0, 1]; returns float32 (N, H, W, 3) in [0, 1].

    The same function of (pixel, intensity) for every view: a constant field scales each view by
    one factor, and a shift between two views passes through a ``"gain"`` / ``"ratio"`` field
    exactly where the field is flat.
    """
    _check_options(correction, sigma_px)
    views = np.asarray(views, np.float32)
    if views.ndim != 4:
        raise ValueError(f"cgan_shared: views must be (N, H, W, 3), got shape {views.shape}")
    missing = [k for k in ("log_gain", "log_exponent", "scale", "output") if k not in fields]
    if missing:
        raise ValueError(f"cgan_shared: the correction's fields lack {', '.join(missing)} (use centre_correction)")
    if views.shape[1:] != np.shape(fields["log_gain"]):
        raise ValueError(f"views {views.shape[1:]} and the correction's fields {np.shape(fields['log_gain'])} differ in size")
    if correction == "tone":
        a = _low_pass(fields["log_gain"], sigma_px)
        b = np.exp(_low_pass(fields["log_exponent"], sigma_px))
        out = np.clip(np.exp(a) * (views.astype(np.float64) * fields["scale"] + _EPS) ** b - _EPS, 0.0, 1.0)
        out = out.astype(np.float32)
    else:
        if correction == "gain":
            log_g = _low_pass(fields["log_gain"], sigma_px)
        else:
            x_n = np.asarray(centre_view, np.float64) * fields["scale"]
            log_g = _low_pass(np.log(np.asarray(fields["output"], np.float64) + _EPS) - np.log(x_n + _EPS), sigma_px)
        log_g = log_g - max(0.0, float(log_g.max()))  # no gain above 1: nothing clipped that was not
        out = views * np.exp(log_g).astype(np.float32)  # in [0, 1]: views in [0, 1], gain in (0, 1]
    if keep_levels:  # the matching recognises clipped and black samples by their level (photometric.py)
        from depth.estimation.photometric import BLACK_LEVEL, SATURATION_LEVEL

        peak = channel_max(views)
        kept = (peak >= SATURATION_LEVEL) | (peak <= BLACK_LEVEL)
        np.copyto(out, views, where=kept[..., None])  # a clipped or black sample stays what it was
        lifted = ~kept & (channel_max(out) <= BLACK_LEVEL)  # no sample becomes black that was not
        np.maximum(out, np.float32(BLACK_LEVEL * 1.01), out=out, where=lifted[..., None])
    return out


def cgan_shared_views(views: np.ndarray, centre: int | None = None, correction: str = DEFAULT_CORRECTION,
                      sigma_px: float = DEFAULT_SIGMA_PX, keep_levels: bool = True,
                      weights: str | os.PathLike | None = None, return_centre_pass: bool = False,
                      **_: Any) -> np.ndarray | tuple[np.ndarray, SingleViewPass]:
    """The ``"cgan_shared"`` method of :mod:`depth.illumination.normalise`.

    ``views`` (N, H, W, 3) float32 in [0, 1]; ``centre`` the index of the view whose correction
    all receive (default ``N // 2``, the centre of an odd square light field flattened row by row;
    :func:`depth.illumination.normalise.normalise_lightfield` passes it); ``weights`` a generator
    file (default: the bundled one).  With ``return_centre_pass`` the result is ``(views, pass)``,
    ``pass`` the generator's output of the centre view (:class:`depth.illumination.cgan.SingleViewPass`).
    """
    views = check_views(views)
    n = views.shape[0]
    centre = n // 2 if centre is None else int(centre)
    if not 0 <= centre < n:
        raise ValueError(f"cgan_shared centre must index one of the {n} views, got {centre}")
    _check_options(correction, sigma_px)  # before the generator runs
    fields = centre_correction(views[centre], weights)
    out = apply_shared_correction(views, fields, views[centre], correction, sigma_px, keep_levels)
    return (out, fields["pass"]) if return_centre_pass else out
