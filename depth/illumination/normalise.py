"""The illumination-normalisation seam of the pipeline (Sec. 3.1-3.2 of Ko et al. 2018).

Every sub-aperture view passes through one named method before the cost volumes are built.
:data:`METHODS` maps a name to ``"module:function"``; the function takes the views as float32
(N, H, W, 3) in [0, 1] plus keyword options and returns an array of the same shape and range.
Modules are imported only when their method is used (torch is heavy).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from depth.lightfield.model import LightField

if TYPE_CHECKING:  # torch is heavy: the generator's module is imported only when a method needs it
    from depth.illumination.cgan import SingleViewPass

__all__ = ["METHODS", "DEFAULT_METHOD", "LIGHTFIELD_OPTIONS", "CENTRE_METHODS", "PASS_METHODS", "GENERATOR_METHODS",
           "normalise_views",
           "normalise_lightfield", "normalise_lightfield_with_centre_pass", "identity"]


def identity(views: np.ndarray, **options: Any) -> np.ndarray:
    """Leave the views as they are."""
    return views


#: method name -> "module:function"
METHODS: dict[str, str] = {
    "identity": "depth.illumination.normalise:identity",
    "fusion": "depth.illumination.fusion:fusion_views",  # Sec. 3.2: CGAN + reflectance (bundled weights)
    "cgan": "depth.illumination.cgan:cgan_views",
    # the centre view's CGAN correction applied to every view (parallax kept; issue 11)
    "cgan_shared": "depth.illumination.shared_correction:cgan_shared_views",
    "reflectance": "depth.illumination.decomposition:reflectance_views",
    "tan-triggs": "depth.illumination.baselines:tan_triggs_views",
    "clahe": "depth.illumination.baselines:clahe_views",
    "shen": "depth.illumination.baselines:shen_views",
    "cidre": "depth.illumination.baselines:cidre_views",
}

#: The method of :func:`normalise_views` / :func:`normalise_lightfield` (and ``palpate
#: normalise``) when none is named: the paper's CGAN + reflectance fusion.  The depth pipeline
#: does not use it by default (``DepthConfig.normalise`` is ``"identity"``): measured on issue 10's
#: paired-lighting scenes, matching on the gain-field generator's output is 1.3-3.9x worse than
#: matching the views (``assets/docs/illumination.md``, *Does the CGAN help depth?*).
DEFAULT_METHOD = "fusion"

#: Options :func:`normalise_lightfield` adds (the caller's win).  CIDRE estimates one smooth
#: illumination surface from all views of a light field.  The intrinsic decomposition (Eq. 3)
#: runs on every view: sharing the centre view's illumination (``shared_illumination=True``,
#: 80x faster) imprints the centre view's texture, which the constraint l >= s lets into l,
#: on all views and pulls the disparity towards 0 (measured on generated skin, 128 px, seed 11,
#: diffuse light: BadPix(0.07) 0.215 shared against 0.062 per view, 0.055 without normalisation).
LIGHTFIELD_OPTIONS: dict[str, dict[str, Any]] = {
    "cidre": {"shared": True},
}
#: Methods that apply one view's correction to all: :func:`normalise_lightfield` tells them which
#: (``centre=``, the centre view's index in the row-major flattened views).
#: They run the generator on that view and return its pass (``return_centre_pass=True``:
#: ``(views, depth.illumination.cgan.SingleViewPass)``).
CENTRE_METHODS = ("cgan_shared",)
#: Methods that take such a pass (``centre_pass=``) and use its output instead of running the
#: generator on the same view again (the depth pipeline's guide after ``cgan_shared``).
PASS_METHODS = ("cgan", "fusion")
#: Methods that run the CGAN generator (``weights=`` names its file): on the centre view alone
#: (:data:`CENTRE_METHODS`) or on every view, ``batch_size`` (default 8) at a time.
GENERATOR_METHODS = ("cgan", "fusion", "cgan_shared")


def _method(name: str) -> Callable[..., np.ndarray]:
    if name not in METHODS:
        raise ValueError(f"unknown normalisation method {name!r}; known: {', '.join(sorted(METHODS))}")
    module_name, func_name = METHODS[name].split(":")
    return getattr(importlib.import_module(module_name), func_name)


def _checked_views(views: np.ndarray) -> np.ndarray:
    views = np.asarray(views, dtype=np.float32)
    if views.ndim != 4 or views.shape[-1] != 3:
        raise ValueError(f"views must have shape (N, H, W, 3), got {views.shape}")
    if not np.all(np.isfinite(views)):
        raise ValueError("views contain NaN or infinite values")
    return views


def _checked_output(out: np.ndarray, views: np.ndarray, method: str) -> np.ndarray:
    out = np.asarray(out, dtype=np.float32)
    if out.shape != views.shape:
        raise RuntimeError(f"normalisation {method!r} changed the shape {views.shape} -> {out.shape}")
    return np.clip(out, 0.0, 1.0)


def normalise_views(views: np.ndarray, method: str = DEFAULT_METHOD, **options: Any) -> np.ndarray:
    """Apply ``method`` to views (N, H, W, 3) float32 in [0, 1]; returns the same shape."""
    views = _checked_views(views)
    return _checked_output(_method(method)(views, **options), views, method)


def normalise_lightfield(lf: LightField, method: str = DEFAULT_METHOD, **options: Any) -> LightField:
    """Return a new light field whose every view went through ``method``."""
    return normalise_lightfield_with_centre_pass(lf, method, **options)[0]


def normalise_lightfield_with_centre_pass(lf: LightField, method: str = DEFAULT_METHOD, **options: Any
                                          ) -> tuple[LightField, "SingleViewPass | None"]:
    """:func:`normalise_lightfield`, and the generator's pass on the centre view where ``method``
    ran one (:data:`CENTRE_METHODS`; else None): give it to a :data:`PASS_METHODS` method of the
    same view (``centre_pass=``) and the generator does not run again."""
    if method == "identity":
        return lf, None
    u, v, h, w, c = lf.views.shape
    options = {**LIGHTFIELD_OPTIONS.get(method, {}), **options}
    views = _checked_views(lf.views.reshape(u * v, h, w, c))
    centre_pass = None
    if method in CENTRE_METHODS:
        options.setdefault("centre", lf.centre_index[0] * v + lf.centre_index[1])
        out, centre_pass = _method(method)(views, return_centre_pass=True, **options)
    else:
        out = _method(method)(views, **options)
    out = _checked_output(out, views, method).reshape(u, v, h, w, c)
    meta = dict(lf.metadata, normalisation=method)
    return LightField(views=out, metadata=meta, ground_truth=lf.ground_truth, validity=lf.validity), centre_pass
