"""Light field -> refined skin heightfield, after Ko, Kim, Kim & Kim (Sensors 2018).

Stages (one module each): ``io`` (readers), ``decode`` (raw lenslet -> views), ``calibrate``
(EPI-slope field curvature, Eq. 4), ``illumination`` and ``cgan`` (Sec. 3.1-3.2), ``cost``
(Eq. 5-11), ``optimize`` (cost-slice filtering, graph cuts on Eq. 12), ``refine`` (Sec. 3.4.2),
``pipeline`` (the only module that knows their order).

``depth`` never imports ``palpation`` or ``devices``.
"""

from depth.heightfield import Heightfield, load_heightfield, save_heightfield
from depth.lightfield import LightField

__all__ = ["Heightfield", "LightField", "load_heightfield", "save_heightfield"]


def __getattr__(name: str):
    """``depth.estimate`` and ``depth.DepthConfig``, imported on first use (OpenCV, SciPy)."""
    if name in ("estimate", "DepthConfig"):
        from depth import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'depth' has no attribute {name!r}")
