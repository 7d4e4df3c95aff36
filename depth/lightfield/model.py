"""The 4-D light field in memory, and its ``.npz`` form.

Conventions
-----------
``views`` is float32 in [0, 1] with shape (U, V, H, W, 3): ``views[u, v]`` is the sub-aperture
view at angular row ``u`` (top to bottom) and angular column ``v`` (left to right).  The
reference (centre) view is ``(uc, vc) = ((U - 1) / 2, (V - 1) / 2)``; U and V must be odd.

Disparity (the HCI benchmark's convention): a centre-view point at (y, x) with disparity ``d``
pixels appears in view (u, v) at ``(y - d * (u - uc), x - d * (v - vc))``.

Metadata keys (all optional; SI units):
``pixel_pitch_m`` (sensor pixel pitch of a view, m), ``baseline_m`` (distance between
neighbouring views' centres of projection, m), ``focal_length_m``, ``focus_distance_m``,
``depth_per_disparity_m`` (metres of height per pixel of disparity, when known),
``spacing_m`` ((dy, dx) metres of the object per view pixel), ``disp_min`` / ``disp_max``
(the scene's disparity range, px), ``source`` (where it came from).
"""

from __future__ import annotations

import io
import math
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from depth.fileio import MAX_CELLS, atomic_save_bytes, check_npz

__all__ = ["LightField", "LightFieldError", "MAX_LIGHTFIELD_BYTES", "to_unit_float",
           "load_lightfield_npz", "save_lightfield_npz"]

#: Refuse light fields whose float32 views would exceed this (bytes); estimate before allocating.
MAX_LIGHTFIELD_BYTES = 6 * 1024**3


class LightFieldError(ValueError):
    """A light field (array or file) that cannot be used; the message says why."""


def to_unit_float(array: np.ndarray, what: str = "views") -> np.ndarray:
    """Convert uint8 / uint16 / float data to float32 in [0, 1].

    Integers are divided by their type's maximum (uint16 data that only uses 12 bits stays
    dark: scale it yourself if you know the bit depth).  Floats must already lie in [0, 1]
    (small excursions from resampling, within 1e-3, are clipped).
    """
    array = np.asarray(array)
    if array.dtype == np.uint8:
        return array.astype(np.float32) / np.float32(255.0)
    if array.dtype == np.uint16:
        return array.astype(np.float32) / np.float32(65535.0)
    if np.issubdtype(array.dtype, np.floating):
        out = array.astype(np.float32, copy=False)
        # min and max propagate NaN and reach ±inf, so two reductions also check finiteness
        lo, hi = (float(out.min()), float(out.max())) if out.size else (0.0, 0.0)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            bad = int(np.count_nonzero(~np.isfinite(out)))
            raise LightFieldError(f"{what} contain {bad} NaN or infinite values")
        if lo < -1e-3 or hi > 1.0 + 1e-3:
            raise LightFieldError(
                f"{what} are floats in [{lo:.4g}, {hi:.4g}]; expected [0, 1] (divide by the white level)"
            )
        if lo < 0.0 or hi > 1.0:
            return np.clip(out, 0.0, 1.0)
        return out  # already in [0, 1]: no copy (float32 input is kept, not duplicated)
    raise LightFieldError(f"{what} must be uint8, uint16 or float, got dtype {array.dtype}")


@dataclass
class LightField:
    """Sub-aperture views (U, V, H, W, 3) float32 in [0, 1], with metadata.

    Grey input of shape (U, V, H, W) is accepted and replicated to three channels.
    ``ground_truth`` is an optional centre-view disparity map (H, W) in pixels (this project's
    convention); ``validity`` an optional per-view weight map (U, V, H, W) in [0, 1].
    """

    views: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    ground_truth: np.ndarray | None = None
    validity: np.ndarray | None = None

    def __post_init__(self) -> None:
        views = np.asarray(self.views)
        if views.ndim == 4:  # grey
            estimate = views.size * 3 * 4
        elif views.ndim == 5:
            estimate = views.size * 4
        else:
            raise LightFieldError(
                f"views must have shape (U, V, H, W, 3) or (U, V, H, W), got {views.shape}"
            )
        if estimate > MAX_LIGHTFIELD_BYTES:
            raise LightFieldError(
                f"light field of shape {views.shape} needs {estimate / 1024**3:.1f} GiB as float32 "
                f"(limit {MAX_LIGHTFIELD_BYTES / 1024**3:.0f} GiB); crop or downsample it"
            )
        if views.ndim == 5 and views.shape[-1] not in (1, 3):
            raise LightFieldError(f"views must have 1 or 3 colour channels, got {views.shape[-1]}")
        u, v, h, w = views.shape[:4]
        if u * v < 2:
            raise LightFieldError(f"a light field needs more than one view, got {u}x{v}")
        if u % 2 == 0 or v % 2 == 0:
            raise LightFieldError(
                f"the angular grid must have odd sizes so that a centre view exists, got {u}x{v} "
                f"(crop one row/column of views)"
            )
        if h < 8 or w < 8:
            raise LightFieldError(f"views of {h}x{w} pixels are too small (at least 8x8)")
        views = to_unit_float(views)
        if views.ndim == 4:
            views = np.repeat(views[..., None], 3, axis=-1)
        elif views.shape[-1] == 1:
            views = np.repeat(views, 3, axis=-1)
        self.views = np.ascontiguousarray(views)
        self.metadata = dict(self.metadata)
        if self.ground_truth is not None:
            gt = np.asarray(self.ground_truth, dtype=np.float32)
            if gt.shape != (h, w):
                raise LightFieldError(f"ground truth must have shape {(h, w)}, got {gt.shape}")
            self.ground_truth = gt
        if self.validity is not None:
            valid = np.asarray(self.validity, dtype=np.float32)
            if valid.shape != (u, v, h, w):
                raise LightFieldError(f"validity must have shape {(u, v, h, w)}, got {valid.shape}")
            lo, hi = (float(valid.min()), float(valid.max())) if valid.size else (0.0, 0.0)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi > 1:  # NaN propagates
                raise LightFieldError("validity weights must be finite and in [0, 1]")
            self.validity = valid

    @property
    def angular_shape(self) -> tuple[int, int]:
        """(U, V): number of angular rows and columns."""
        return self.views.shape[0], self.views.shape[1]

    @property
    def spatial_shape(self) -> tuple[int, int]:
        """(H, W): pixels of each view."""
        return self.views.shape[2], self.views.shape[3]

    @property
    def centre_index(self) -> tuple[int, int]:
        """(uc, vc): angular index of the reference view."""
        return self.views.shape[0] // 2, self.views.shape[1] // 2

    @property
    def centre_view(self) -> np.ndarray:
        """The reference view (H, W, 3) float32."""
        uc, vc = self.centre_index
        return self.views[uc, vc]


def save_lightfield_npz(lf: LightField, path: str | Path, dtype: str = "uint8") -> Path:
    """Write ``lf`` as a compressed ``.npz`` (key ``views`` in ``dtype``: uint8, uint16 or float32).

    Metadata goes to ``metadata_json``; ``ground_truth`` and ``validity`` when present.
    """
    if dtype == "uint8":
        views = np.round(lf.views * 255.0).astype(np.uint8)
    elif dtype == "uint16":
        views = np.round(lf.views * 65535.0).astype(np.uint16)
    elif dtype == "float32":
        views = lf.views.astype(np.float32)
    else:
        raise LightFieldError(f"dtype must be uint8, uint16 or float32, got {dtype!r}")
    arrays: dict[str, np.ndarray] = {
        "views": views,
        "metadata_json": np.asarray(json.dumps(lf.metadata, sort_keys=True, default=str)),
    }
    if lf.ground_truth is not None:
        arrays["ground_truth"] = lf.ground_truth
    if lf.validity is not None:
        arrays["validity"] = lf.validity.astype(np.float32)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    path = Path(path)
    atomic_save_bytes(path, buffer.getvalue())
    return path


def load_lightfield_npz(path: str | Path, metadata: Mapping[str, Any] | None = None) -> LightField:
    """Read a light field ``.npz`` with key ``views`` (uint8, uint16 or float in [0, 1]).

    Optional keys: ``metadata_json``, ``ground_truth`` (centre-view disparity, px),
    ``validity``.  ``metadata`` overrides entries of the file's metadata.
    """
    path = Path(path)
    if not path.is_file():
        raise LightFieldError(f"{path}: no such file")
    # headers first: at most 2**26 pixels of 3 channels per array, MAX_LIGHTFIELD_BYTES in all
    check_npz(path, max_cells=3 * MAX_CELLS, max_bytes=MAX_LIGHTFIELD_BYTES, error=LightFieldError, what="light field")
    try:
        with np.load(path, allow_pickle=False) as data:
            if "views" not in data.files:
                raise LightFieldError(f"{path}: no 'views' array (found {sorted(data.files)})")
            contents = {key: data[key] for key in data.files}
    except LightFieldError:
        raise
    except Exception as exc:
        raise LightFieldError(f"{path}: not a readable .npz light field ({exc})") from exc
    meta: dict[str, Any] = {}
    if "metadata_json" in contents:
        try:
            meta = json.loads(str(contents["metadata_json"]))
        except json.JSONDecodeError as exc:
            raise LightFieldError(f"{path}: metadata_json is not valid JSON ({exc})") from exc
    meta.update(metadata or {})
    meta.setdefault("source", str(path))
    try:
        return LightField(views=contents["views"], metadata=meta,
                          ground_truth=contents.get("ground_truth"), validity=contents.get("validity"))
    except LightFieldError as exc:
        raise LightFieldError(f"{path}: {exc}") from exc
