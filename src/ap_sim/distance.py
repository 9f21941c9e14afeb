"""Exact point-to-mesh distances near the surface, for collision checks and free space.

Triangles are bucketed in a uniform 3-D grid, each one in every cell its bounding box,
grown by ``max_radius``, touches. A query point then only meets the triangles of its own
cell, and the distance to each is exact (closest point on the triangle), so a sphere test
``distance < radius`` is exact for any radius up to ``max_radius``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from trimesh.triangles import closest_point

from ap_sim.errors import SimError

_MAX_PAIRS = 1_000_000
"""Point-triangle pairs evaluated at once (bounds memory to a few hundred MB)."""


class MeshDistance:
    """Distances from points to a triangle mesh, exact below ``max_radius``.

    Args:
        vertices: (V, 3) vertex positions, metres.
        faces: (F, 3) vertex indices per triangle.
        max_radius: largest distance reported exactly, metres; farther points get +inf.
        cell: bucket edge length, metres.
    """

    def __init__(
        self,
        vertices: npt.ArrayLike,
        faces: npt.ArrayLike,
        max_radius: float = 0.5,
        cell: float = 0.25,
    ) -> None:
        verts = np.asarray(vertices, dtype=np.float64)
        tris = np.asarray(faces, dtype=np.int64)
        if len(tris) == 0:
            raise SimError("distance queries need at least one triangle; the mesh has none")
        if not max_radius > 0 or not cell > 0:
            raise SimError(f"max_radius and cell must be > 0; got {max_radius} and {cell}")
        self.max_radius = float(max_radius)
        self._tri = verts[tris]
        lo = self._tri.min(axis=1) - max_radius
        hi = self._tri.max(axis=1) + max_radius
        extent = hi.max(axis=0) - lo.min(axis=0)
        # Keep the dense cell table bounded for very large scenes.
        cell = max(float(cell), float(np.cbrt(np.prod(extent) / 2.0e7)))
        self.cell = cell
        self.origin = lo.min(axis=0) - cell
        self.dims = np.floor((hi.max(axis=0) - self.origin) / cell).astype(np.int64) + 2
        lo_i = np.floor((lo - self.origin) / cell).astype(np.int64)
        hi_i = np.floor((hi - self.origin) / cell).astype(np.int64)
        span = hi_i - lo_i + 1
        count = np.prod(span, axis=1)
        tri_idx = np.repeat(np.arange(len(tris)), count)
        start = np.repeat(np.cumsum(count) - count, count)
        k = np.arange(len(tri_idx)) - start
        sx, sy = span[tri_idx, 0], span[tri_idx, 1]
        ix = lo_i[tri_idx, 0] + k % sx
        iy = lo_i[tri_idx, 1] + (k // sx) % sy
        iz = lo_i[tri_idx, 2] + k // (sx * sy)
        cell_id = (ix * self.dims[1] + iy) * self.dims[2] + iz
        order = np.argsort(cell_id, kind="stable")
        self._cell_tris = tri_idx[order].astype(np.int32)
        n_cells = int(np.prod(self.dims))
        self._cell_start = np.zeros(n_cells + 1, np.int64)
        np.cumsum(np.bincount(cell_id, minlength=n_cells), out=self._cell_start[1:])

    def _cells_of(self, points: np.ndarray) -> np.ndarray:
        idx = np.floor((points - self.origin) / self.cell).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < self.dims), axis=1)
        idx = np.clip(idx, 0, self.dims - 1)
        cell_id = (idx[:, 0] * self.dims[1] + idx[:, 1]) * self.dims[2] + idx[:, 2]
        return np.where(inside, cell_id, -1)

    def distance(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Distance from each point to the nearest triangle.

        Args:
            points: (N, 3) query points, metres.

        Returns:
            (N,) metres; exact where below ``max_radius``, +inf where no triangle is within
            ``max_radius`` (values between ``max_radius`` and the bucket reach may appear).
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(pts), np.inf)
        if len(pts) == 0:
            return out
        cell_id = self._cells_of(pts)
        valid = cell_id >= 0
        begin = np.zeros(len(pts), np.int64)
        end = np.zeros(len(pts), np.int64)
        begin[valid] = self._cell_start[cell_id[valid]]
        end[valid] = self._cell_start[cell_id[valid] + 1]
        count = end - begin
        cum = np.cumsum(count)
        first = 0
        while first < len(pts):
            # Grow the chunk until it holds about _MAX_PAIRS pairs (at least one point).
            base = cum[first - 1] if first > 0 else 0
            last = int(np.searchsorted(cum, base + _MAX_PAIRS, side="right"))
            last = min(max(last, first + 1), len(pts))
            sel = np.arange(first, last)
            c = count[sel]
            has = c > 0
            if np.any(has):
                sel, c = sel[has], c[has]
                pt_idx = np.repeat(sel, c)
                offs = np.repeat(np.cumsum(c) - c, c)
                k = np.arange(len(pt_idx)) - offs
                tri = self._cell_tris[np.repeat(begin[sel], c) + k]
                closest = closest_point(self._tri[tri], pts[pt_idx])
                d = np.linalg.norm(closest - pts[pt_idx], axis=1)
                out[sel] = np.minimum.reduceat(d, np.cumsum(c) - c)
            first = last
        return out


__all__ = [
    "MeshDistance",
]
