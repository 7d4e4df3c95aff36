"""Orbit camera: yaw and pitch about a target point, distance for zoom, pan of the target.

Matrices are numpy (4, 4) float64 acting on column vectors; :func:`gl_matrix` turns one into
the column-major 16-tuple OpenGL wants.  Window coordinates are OpenGL's: pixels, origin at
the bottom-left corner of the window, y up.  World ("display") coordinates are the
heightfield frame with z multiplied by the height exaggeration (see :mod:`.mesh`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["OrbitCamera", "perspective", "look_at", "gl_matrix"]


def gl_matrix(m: np.ndarray) -> tuple[float, ...]:
    """A (4, 4) matrix as the column-major 16-tuple of OpenGL."""
    return tuple(float(v) for v in np.asarray(m, dtype=np.float64).T.ravel())


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL perspective projection (clip space z in [-1, 1])."""
    if not (0 < near < far) or aspect <= 0 or not 0 < fov_y_deg < 180:
        raise ValueError(f"perspective: bad fov {fov_y_deg}, aspect {aspect}, near {near}, far {far}")
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """View matrix of a camera at ``eye`` looking at ``target`` with ``up`` roughly up."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclass
class OrbitCamera:
    """A camera orbiting ``target`` (display coordinates, metres).

    ``yaw_deg``: azimuth about +z (0 looks along -x from the +x side; -90 sits at -y, the
    user's side, looking away from the user); ``pitch_deg``: elevation above the x-y plane,
    kept in [5, 89]; ``distance_m``: from target to eye; ``fov_y_deg``: vertical field of view.
    """

    target: np.ndarray
    distance_m: float
    yaw_deg: float = -90.0
    pitch_deg: float = 55.0
    fov_y_deg: float = 35.0

    MIN_PITCH = 5.0
    MAX_PITCH = 89.0

    @classmethod
    def framing(cls, extent_xy_m: tuple[float, float], centre: np.ndarray) -> "OrbitCamera":
        """A camera that shows a patch of ``(width_x, height_y)`` metres centred on ``centre``."""
        diag = math.hypot(*extent_xy_m)
        return cls(target=np.asarray(centre, dtype=np.float64), distance_m=1.45 * diag)

    @property
    def eye(self) -> np.ndarray:
        """Eye position, display coordinates."""
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        d = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
        return self.target + self.distance_m * d

    def view_matrix(self) -> np.ndarray:
        """World -> eye."""
        return look_at(self.eye, self.target, np.array([0.0, 0.0, 1.0]))

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """Eye -> clip, near and far planes scaled with the distance."""
        return perspective(self.fov_y_deg, aspect, 0.02 * self.distance_m, 20.0 * self.distance_m)

    def view_projection(self, width_px: int, height_px: int) -> np.ndarray:
        """World -> clip for a viewport of the given size."""
        return self.projection_matrix(width_px / max(height_px, 1)) @ self.view_matrix()

    # -- interaction -------------------------------------------------------------------------
    def orbit(self, d_yaw_deg: float, d_pitch_deg: float) -> None:
        """Turn about the target."""
        self.yaw_deg = (self.yaw_deg + d_yaw_deg) % 360.0
        self.pitch_deg = min(max(self.pitch_deg + d_pitch_deg, self.MIN_PITCH), self.MAX_PITCH)

    def zoom(self, factor: float) -> None:
        """Multiply the distance by ``factor`` (< 1 moves closer)."""
        if not factor > 0:
            raise ValueError(f"zoom factor must be positive, got {factor}")
        self.distance_m *= factor

    def pan(self, dx_px: float, dy_px: float, height_px: int) -> None:
        """Move the target in the view plane by a drag of (dx, dy) pixels."""
        view = self.view_matrix()
        right, up = view[0, :3], view[1, :3]
        metres_per_px = 2.0 * self.distance_m * math.tan(math.radians(self.fov_y_deg) / 2) / max(height_px, 1)
        self.target = self.target - (dx_px * right + dy_px * up) * metres_per_px

    # -- picking -----------------------------------------------------------------------------
    def project(self, points: np.ndarray, width_px: int, height_px: int) -> np.ndarray:
        """World points (N, 3) -> window coordinates (N, 2) (origin bottom-left, pixels).

        Pixel centres are at half-integers, as in OpenGL: column ``c`` covers [c, c + 1).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        hom = np.concatenate([pts, np.ones((pts.shape[0], 1))], axis=1)
        clip = hom @ self.view_projection(width_px, height_px).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.stack([(ndc[:, 0] + 1) * width_px / 2, (ndc[:, 1] + 1) * height_px / 2], axis=1)

    def ray(self, x_px: float, y_px: float, width_px: int, height_px: int) -> tuple[np.ndarray, np.ndarray]:
        """The ray (origin, unit direction) through window point (x, y), world coordinates."""
        inv = np.linalg.inv(self.view_projection(width_px, height_px))
        ndc = np.array([2 * x_px / width_px - 1, 2 * y_px / height_px - 1])
        near = inv @ np.array([ndc[0], ndc[1], -1.0, 1.0])
        far = inv @ np.array([ndc[0], ndc[1], 1.0, 1.0])
        near, far = near[:3] / near[3], far[:3] / far[3]
        d = far - near
        return near, d / np.linalg.norm(d)

    def pick_plane(self, x_px: float, y_px: float, width_px: int, height_px: int,
                   plane_z: float) -> np.ndarray | None:
        """Where the ray through (x, y) meets the plane ``z = plane_z`` (world), or ``None``."""
        origin, direction = self.ray(x_px, y_px, width_px, height_px)
        if abs(direction[2]) < 1e-9:
            return None
        t = (plane_z - origin[2]) / direction[2]
        if t <= 0:
            return None
        return origin + t * direction
