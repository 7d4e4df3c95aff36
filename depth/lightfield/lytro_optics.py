"""Optical constants of a first-generation Lytro over skin: what real input looks like.

These describe the camera the project's light fields come from (decoded views of a
first-generation Lytro at macro distance over a finger), so they live with the light-field
input; the depth pipeline takes its defaults for files without metadata from here
(:data:`depth.pipeline.DEFAULT_SPACING_M`, :data:`depth.pipeline.DEFAULT_DEPTH_PER_DISPARITY_M`)
and the generators' camera model (:mod:`depth.synthetic.camera`) renders with the same numbers.

Neighbouring sub-aperture views look at the skin from directions
:data:`LYTRO_VIEW_ANGLE_STEP_DEG` apart (about 1.3-1.5° at macro distance), so a surface point
``h`` metres above the focal plane moves by ``h tan(step) / spacing`` pixels between
neighbouring views and the height per pixel of disparity is ``spacing / tan(step)``
(:func:`lytro_depth_per_disparity_m`, 1.23 mm at 30 µm pixels).
"""

from __future__ import annotations

import math

__all__ = ["LYTRO_VIEW_ANGLE_STEP_DEG", "LYTRO_SPACING_M", "lytro_depth_per_disparity_m"]

#: Angle between neighbouring sub-aperture views of a first-generation Lytro over skin (degrees).
LYTRO_VIEW_ANGLE_STEP_DEG = 1.4
#: Object-side pixel size of a first-generation Lytro's decoded views at macro distance (m).
LYTRO_SPACING_M = 30e-6


def lytro_depth_per_disparity_m(spacing_m: float = LYTRO_SPACING_M,
                                view_angle_step_deg: float = LYTRO_VIEW_ANGLE_STEP_DEG) -> float:
    """Height (m) per pixel of disparity: ``spacing_m / tan(view_angle_step)``."""
    return float(spacing_m) / math.tan(math.radians(view_angle_step_deg))
