"""The bundled sample heightfield: where it lives and how it was made.

``assets/samples/skin_heightfield.npz`` is what ``palpate --sim`` touches by default.  Until
the depth pipeline's output on the bundled light field replaces it (same path, same format),
it is generated procedurally by :func:`make_sample_heightfield` from
:func:`depth.skin_model.generate_skin`: a 15.4 mm patch (384 x 384 px at 40 µm) of finger
skin with a dome, rhombic primary furrows, wrinkles and pores.  Regenerate it with::

    python -m palpation.samples            # writes assets/samples/skin_heightfield.npz
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from assets import ASSETS_DIR, asset_path
from depth.heightfield import Heightfield, save_heightfield
from depth.skin_model import SKIN_MODEL_VERSION, generate_skin

__all__ = ["SAMPLE_HEIGHTFIELD", "sample_heightfield_path", "make_sample_heightfield"]

#: Location under ``assets/`` of the bundled heightfield.
SAMPLE_HEIGHTFIELD = ("samples", "skin_heightfield.npz")

SAMPLE_SHAPE = (384, 384)
SAMPLE_SPACING_M = 40e-6
SAMPLE_SEED = 2018
#: Heights are rounded to this step before saving (far below any relief; helps compression).
SAMPLE_HEIGHT_STEP_M = 1e-8


def sample_heightfield_path() -> Path:
    """Path of the bundled sample heightfield (``FileNotFoundError`` if the install lacks it)."""
    return asset_path(*SAMPLE_HEIGHTFIELD)


def make_sample_heightfield(path: str | Path | None = None, shape: tuple[int, int] = SAMPLE_SHAPE,
                            spacing_m: float = SAMPLE_SPACING_M, seed: int = SAMPLE_SEED) -> Path:
    """Generate the procedural sample and save it (default: the bundled asset's path)."""
    patch = generate_skin(shape, spacing_m, seed)
    z = np.round(patch.height_m.astype(np.float64) / SAMPLE_HEIGHT_STEP_M) * SAMPLE_HEIGHT_STEP_M
    hf = Heightfield(
        z=z.astype(np.float32),
        spacing_m=patch.spacing_m,
        metadata={
            "source": "procedural: depth.skin_model.generate_skin",
            "skin_model_version": SKIN_MODEL_VERSION,
            "seed": int(seed),
            "shape": list(shape),
            "spacing_m": float(spacing_m),
            "generator": "palpation.samples.make_sample_heightfield",
            "note": "placeholder until the depth pipeline's output on the bundled light field replaces it",
        },
    )
    target = Path(path) if path is not None else ASSETS_DIR.joinpath(*SAMPLE_HEIGHTFIELD)
    return save_heightfield(hf, target)


if __name__ == "__main__":
    written = make_sample_heightfield(sys.argv[1] if len(sys.argv) > 1 else None)
    print(f"wrote {written} ({written.stat().st_size / 1024:.0f} KiB)")
