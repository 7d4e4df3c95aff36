"""Light-field input: the in-memory light field, its readers, raw decoding and calibration.

One module per step, in the order a raw picture goes through them:

``model``         :class:`LightField` (U, V, H, W, 3 float32 in [0, 1]) and its ``.npz`` form
``read``          :func:`read_lightfield`, the one entry point that detects the format
``formats/``      one reader per format (HCI folder, sub-aperture folder, ESLF, LFP, raw) + PFM
``lfp``           the Lytro LFP/LFR container (sections, metadata, packed raw)
``lenslet_grid``  fitting the hexagonal lenslet grid on a white image
``demosaic``      Bayer demosaicing of a lenslet image
``decode``        raw lenslet image + white image -> sub-aperture views (devignetting, hex -> rect)
``calibrate``     field-curvature calibration from EPI slopes (Eq. 4 of Ko et al. 2018)
``image_io``      plain RGB image files (8/16 bit) in and out
``lytro_optics``  the optical constants of a first-generation Lytro over skin (defaults for input without metadata)

This room imports only :mod:`depth.fileio` from the rest of ``depth``.
"""

from depth.lightfield.model import (MAX_LIGHTFIELD_BYTES, LightField, LightFieldError, load_lightfield_npz,
                                    save_lightfield_npz, to_unit_float)

__all__ = ["LightField", "LightFieldError", "MAX_LIGHTFIELD_BYTES", "to_unit_float", "load_lightfield_npz",
           "save_lightfield_npz", "read_lightfield"]


def read_lightfield(*args, **kwargs):
    """:func:`depth.lightfield.read.read_lightfield` (imported on first use)."""
    from depth.lightfield.read import read_lightfield as _read

    return _read(*args, **kwargs)
