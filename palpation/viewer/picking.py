"""What lies under the pointer: the ray from the camera meets the (exaggerated) skin.

The mouse stylus needs the skin point under the pointer.  Intersecting the ray with a flat
plane would be off by the parallax of the relief (heights are drawn ``exaggeration`` times
higher: a 0.4 mm dome drawn x6 shifts the hit by millimetres at a 55 degree view), so the ray
is marched against the heightfield itself: uniform steps between the planes of the highest and
lowest point, then bisection on the first sign change.  Heights between grid points are
bilinear (this is for picking and display; the servo loop uses its own C2 surface).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

__all__ = ["HeightfieldPicker"]


class HeightfieldPicker:
    """Heights and ray hits on a heightfield ``z`` (H, W) metres, grid spacing ``(dy, dx)`` metres.

    Coordinates are the heightfield's frame (x along columns, y along rows, origin at the first
    cell's centre); display coordinates are the same with z multiplied by the exaggeration.
    """

    def __init__(self, z: np.ndarray, spacing_m: tuple[float, float]) -> None:
        self.z = np.asarray(z, dtype=np.float64)
        self.dy, self.dx = (float(s) for s in spacing_m)
        self.extent = ((self.z.shape[1] - 1) * self.dx, (self.z.shape[0] - 1) * self.dy)
        self.z_min, self.z_max = float(self.z.min()), float(self.z.max())

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Bilinear height (metres) at points (x, y) metres; clamped to the patch."""
        cols = np.clip(np.asarray(x, dtype=np.float64) / self.dx, 0, self.z.shape[1] - 1)
        rows = np.clip(np.asarray(y, dtype=np.float64) / self.dy, 0, self.z.shape[0] - 1)
        return ndimage.map_coordinates(self.z, [np.atleast_1d(rows), np.atleast_1d(cols)], order=1, mode="nearest")

    def intersect(self, origin: np.ndarray, direction: np.ndarray, exaggeration: float,
                  steps: int = 96, refine: int = 24) -> np.ndarray | None:
        """First point (display coordinates) where the ray meets the exaggerated skin, or ``None``.

        The ray must come from above (the camera); a ray that misses the patch returns ``None``.
        """
        o = np.asarray(origin, dtype=np.float64)
        d = np.asarray(direction, dtype=np.float64)
        top, bottom = self.z_max * exaggeration, self.z_min * exaggeration
        if d[2] >= 0 or o[2] <= bottom:
            return None
        t_top = max((top - o[2]) / d[2], 0.0)
        t_bottom = (bottom - o[2]) / d[2]
        t = np.linspace(t_top, t_bottom, steps + 1)
        pts = o[None, :] + t[:, None] * d[None, :]
        inside = (pts[:, 0] >= 0) & (pts[:, 0] <= self.extent[0]) & (pts[:, 1] >= 0) & (pts[:, 1] <= self.extent[1])
        gap = pts[:, 2] - self.height_at(pts[:, 0], pts[:, 1]) * exaggeration  # > 0 above the skin
        below = np.nonzero((gap <= 0) & inside)[0]
        if below.size == 0:
            return None
        k = int(below[0])
        if k == 0:
            return pts[0]
        lo, hi = t[k - 1], t[k]
        for _ in range(refine):
            mid = 0.5 * (lo + hi)
            p = o + mid * d
            if p[2] - float(self.height_at(p[0], p[1])[0]) * exaggeration > 0:
                lo = mid
            else:
                hi = mid
        return o + hi * d
