"""Triangle meshes for the viewer, built with numpy (no OpenGL here, so they test anywhere).

The skin surface is the heightfield as a regular triangle grid in the heightfield's own frame
(x along columns, y along rows, origin at the centre of the first cell, z as in ``z``; metres).
Height exaggeration is *not* baked in: the viewer scales z in the model matrix and the shader
scales normals by the inverse transpose (``diag(1, 1, 1/e)``), so changing it costs nothing.
Large grids are subsampled with a uniform stride to at most ``max_vertices`` vertices (the
picture needs far fewer vertices than the haptic surface has cells; the servo loop always uses
the full-resolution grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Mesh", "surface_mesh", "sphere_mesh", "arrow_mesh", "grid_stride"]

#: Default vertex budget of the surface mesh (about 1 M triangles at most, fast on llvmpipe).
DEFAULT_MAX_VERTICES = 160_000


@dataclass(frozen=True)
class Mesh:
    """An indexed triangle mesh: ``positions`` (N, 3) float32, ``normals`` (N, 3) float32 unit,
    ``uv`` (N, 2) float32 texture coordinates in [0, 1], ``indices`` (M,) uint32 (triangles)."""

    positions: np.ndarray
    normals: np.ndarray
    uv: np.ndarray
    indices: np.ndarray

    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return int(self.indices.size // 3)


def grid_stride(shape: tuple[int, int], max_vertices: int) -> int:
    """Smallest integer stride that keeps a subsampled (H, W) grid within ``max_vertices``."""
    if max_vertices < 4:
        raise ValueError(f"max_vertices must be at least 4, got {max_vertices}")
    h, w = shape
    stride = 1
    while math.ceil(h / stride) * math.ceil(w / stride) > max_vertices:
        stride += 1
    return stride


def _grid_indices(rows: int, cols: int) -> np.ndarray:
    """Two counter-clockwise (seen from +z) triangles per grid cell, row-major vertices."""
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    v00 = (i * cols + j).ravel()
    v01 = v00 + 1
    v10 = v00 + cols
    v11 = v10 + 1
    # x grows with j, y with i: (v00, v01, v11) runs counter-clockwise seen from +z.
    tris = np.stack([v00, v01, v11, v00, v11, v10], axis=1)
    return tris.astype(np.uint32).ravel()


def surface_mesh(z: np.ndarray, spacing_m: tuple[float, float],
                 max_vertices: int = DEFAULT_MAX_VERTICES) -> Mesh:
    """The heightfield ``z`` (H, W) metres on spacing ``(dy, dx)`` metres as a triangle grid.

    Normals come from central differences of the (subsampled) surface, ``n ~ (-dz/dx, -dz/dy,
    1)``; ``uv = (x / x_max, y / y_max)`` so that a texture whose first row is the heightfield's
    row 0 maps onto it directly.
    """
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(f"surface_mesh: z must be a 2-D grid of at least 2x2, got shape {z.shape}")
    dy, dx = (float(s) for s in spacing_m)
    if not (dy > 0 and dx > 0):
        raise ValueError(f"surface_mesh: spacing_m must be positive, got {spacing_m!r}")
    stride = grid_stride(z.shape, max_vertices)
    rows_idx = np.arange(0, z.shape[0], stride)
    cols_idx = np.arange(0, z.shape[1], stride)
    zs = z[np.ix_(rows_idx, cols_idx)]
    rows, cols = zs.shape
    y = rows_idx * dy
    x = cols_idx * dx
    xx, yy = np.meshgrid(x, y)
    gy, gx = np.gradient(zs, dy * stride, dx * stride)
    normals = np.stack([-gx, -gy, np.ones_like(zs)], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    x_max = max((z.shape[1] - 1) * dx, dx)
    y_max = max((z.shape[0] - 1) * dy, dy)
    uv = np.stack([xx / x_max, yy / y_max], axis=-1)
    positions = np.stack([xx, yy, zs], axis=-1)
    return Mesh(
        positions=positions.reshape(-1, 3).astype(np.float32),
        normals=normals.reshape(-1, 3).astype(np.float32),
        uv=uv.reshape(-1, 2).astype(np.float32),
        indices=_grid_indices(rows, cols),
    )


def sphere_mesh(n_lat: int = 12, n_lon: int = 24) -> Mesh:
    """A unit sphere (radius 1, centre 0) as a latitude-longitude grid."""
    theta = np.linspace(0.0, math.pi, n_lat + 1)
    phi = np.linspace(0.0, 2.0 * math.pi, n_lon + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    pos = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    uv = np.stack([ph / (2 * math.pi), th / math.pi], axis=-1)
    idx = _grid_indices(n_lat + 1, n_lon + 1)
    pos = pos.reshape(-1, 3).astype(np.float32)
    return Mesh(positions=pos, normals=pos.copy(), uv=uv.reshape(-1, 2).astype(np.float32), indices=idx)


def arrow_mesh(shaft_radius: float = 0.04, head_radius: float = 0.10, head_length: float = 0.25,
               n_sides: int = 16) -> Mesh:
    """An arrow of unit length along +z from the origin: a cylinder shaft and a cone head.

    Radii and head length are fractions of the length; the viewer scales the arrow's x-y by its
    on-screen thickness and z by the force's magnitude times the force scale.
    """
    if not 0 < head_length < 1:
        raise ValueError(f"arrow_mesh: head_length must be in (0, 1), got {head_length}")
    ang = np.linspace(0.0, 2.0 * math.pi, n_sides, endpoint=False)
    c, s = np.cos(ang), np.sin(ang)
    z_head = 1.0 - head_length
    rings = [  # (radius, z, normal_z) of each ring
        (shaft_radius, 0.0, 0.0),
        (shaft_radius, z_head, 0.0),
        (head_radius, z_head, head_radius / head_length),
        (0.0, 1.0, head_radius / head_length),
    ]
    positions, normals = [], []
    for radius, zr, nz in rings:
        positions.append(np.stack([radius * c, radius * s, np.full_like(c, zr)], axis=1))
        n = np.stack([c, s, np.full_like(c, nz)], axis=1)
        normals.append(n / np.linalg.norm(n, axis=1, keepdims=True))
    # Cap of the head's base (a disc facing -z) and of the shaft's foot.
    positions.append(np.stack([head_radius * c, head_radius * s, np.full_like(c, z_head)], axis=1))
    normals.append(np.tile([0.0, 0.0, -1.0], (n_sides, 1)))
    pos = np.concatenate(positions)
    nrm = np.concatenate(normals)
    tris = []
    for ring in (0, 2):  # shaft side (rings 0-1) and cone side (rings 2-3)
        a0, b0 = ring * n_sides, (ring + 1) * n_sides
        for k in range(n_sides):
            k1 = (k + 1) % n_sides
            tris += [(a0 + k, a0 + k1, b0 + k1), (a0 + k, b0 + k1, b0 + k)]
    cap0 = 4 * n_sides
    for k in range(1, n_sides - 1):
        tris.append((cap0, cap0 + k + 1, cap0 + k))
    uv = np.zeros((pos.shape[0], 2), dtype=np.float32)
    return Mesh(pos.astype(np.float32), nrm.astype(np.float32), uv, np.asarray(tris, dtype=np.uint32).ravel())
