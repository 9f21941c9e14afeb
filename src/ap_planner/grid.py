"""Occupancy slice -> traversability, Dijkstra shortest paths, line-of-sight shortcutting.

Cells are indexed ``(row, col)`` with row along +y and col along +x, as in
``nav_msgs/OccupancyGrid`` and ``ap_msgs_py.occupancy.GridMap``: the centre of cell
``(i, j)`` is ``origin[:2] + ((j + 0.5) * res, (i + 0.5) * res)``.

Traversable = known free, farther than the dilation radius from every occupied cell, and
(``margin_cells``, default 1) not 8-adjacent to a cell that is not known free (unknown or
occupied). Unknown cells are never
traversable, neither as goals nor on paths: a path through space nobody has seen could run
into a wall nobody has seen. The one-cell margin around unknown space matters as much: a
goal at the edge of the map (a frontier cell) lies 0.1 m from space nobody has seen, less
than the body's radius, and a cell counts as free once any ray passed any part of it, so an
unseen surface can fill most of a free cell at that edge. Without the margin, 12 of 22
baseline explorations in ``benchmarks/core_explore.py`` touched such surfaces; with it none
did (docs/design-notes.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .config import GridConfig
from .errors import PlannerError

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "GridLike",
    "Path2D",
    "PlanningGrid",
    "ShortestPaths",
    "build_planning_grid",
    "line_of_sight",
    "plan_path",
    "shortcut",
    "shortest_paths",
    "supercover_cells",
]

UNKNOWN = -1
FREE = 0
OCCUPIED = 100

_SQRT2 = float(np.sqrt(2.0))


class GridLike(Protocol):
    """What the planner needs of an occupancy slice (``ap_msgs_py.occupancy.GridMap`` fits)."""

    data: npt.NDArray[np.int8]
    resolution: float
    origin: npt.NDArray[np.float64]


@dataclass(frozen=True)
class PlanningGrid:
    """Traversability of an occupancy slice after obstacle dilation."""

    traversable: npt.NDArray[np.bool_]
    """(H, W) known free and clear of the dilated obstacles."""
    free: npt.NDArray[np.bool_]
    """(H, W) known free (before dilation)."""
    occupied: npt.NDArray[np.bool_]
    """(H, W) occupied (before dilation)."""
    unknown: npt.NDArray[np.bool_]
    """(H, W) never observed."""
    resolution: float
    """Cell edge, m."""
    origin: npt.NDArray[np.float64]
    """(2,) xy of cell (0, 0)'s corner, m."""

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) cells."""
        return self.traversable.shape  # type: ignore[return-value]

    def world_to_cell(self, xy: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """(..., 2) xy in metres -> (..., 2) integer (row, col); may be out of bounds."""
        xy = np.asarray(xy, dtype=np.float64)
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def cell_to_world(self, rc: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(..., 2) (row, col) -> (..., 2) xy of the cell centres, m."""
        rc = np.asarray(rc, dtype=np.float64)
        x = self.origin[0] + (rc[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (rc[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def world_to_continuous(self, xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(..., 2) xy in metres -> (..., 2) continuous (row, col) cell coordinates."""
        xy = np.asarray(xy, dtype=np.float64)
        col = (xy[..., 0] - self.origin[0]) / self.resolution
        row = (xy[..., 1] - self.origin[1]) / self.resolution
        return np.stack([row, col], axis=-1)

    def inside(self, rc: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(..., 2) (row, col) -> (...) whether inside the grid."""
        rc = np.asarray(rc)
        h, w = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)


def _disk(radius_cells: float) -> npt.NDArray[np.bool_]:
    r = int(np.ceil(radius_cells))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return (xx**2 + yy**2) <= radius_cells**2 + 1e-9


def build_planning_grid(grid: GridLike, config: GridConfig | None = None) -> PlanningGrid:
    """Dilate the occupied cells of an occupancy slice and mark what can be flown through.

    Args:
        grid: slice with ``data`` (H, W) int8 (-1 unknown, 0 free, 100 occupied; other
            values > 0 count as occupied), ``resolution`` (m) and ``origin`` (3,) m.
        config: dilation settings (default: one cell).

    Returns:
        The traversability masks.

    Raises:
        PlannerError: the slice is empty, not 2-D or its resolution is not positive.
    """
    config = config or GridConfig()
    data = np.asarray(grid.data)
    if data.ndim != 2 or data.size == 0:
        raise PlannerError(f"occupancy slice must be a non-empty (H, W) array, got {data.shape}")
    resolution = float(grid.resolution)
    if not resolution > 0:
        raise PlannerError(f"occupancy resolution must be > 0 m, got {resolution}")
    origin = np.asarray(grid.origin, dtype=np.float64).reshape(-1)
    if origin.size < 2:
        raise PlannerError(f"occupancy origin must have x and y, got {origin}")
    unknown = data < 0
    occupied = data > 0
    free = data == 0
    radius = config.radius_cells(resolution)
    if radius > 0 and occupied.any():
        blocked = ndimage.binary_dilation(occupied, structure=_disk(radius))
    else:
        blocked = occupied
    # A margin around everything not known free (module docstring).
    if config.margin_cells > 0 and not free.all():
        ring = np.ones((2 * config.margin_cells + 1,) * 2, bool)
        blocked = blocked | ndimage.binary_dilation(~free, structure=ring)
    return PlanningGrid(
        traversable=free & ~blocked,
        free=free,
        occupied=occupied,
        unknown=unknown,
        resolution=resolution,
        origin=origin[:2].copy(),
    )


class ShortestPaths(NamedTuple):
    """Single-source Dijkstra over the 8-connected traversable cells."""

    start_cell: tuple[int, int]
    """(row, col) the search started from."""
    distance: npt.NDArray[np.float64]
    """(H, W) path length from the start cell, m; +inf where unreachable."""
    predecessors: npt.NDArray[np.int32]
    """(H * W,) flat index of each cell's predecessor; negative for none."""

    @property
    def reachable(self) -> npt.NDArray[np.bool_]:
        """(H, W) cells with a finite path from the start."""
        return np.isfinite(self.distance)

    def cell_path(self, goal: tuple[int, int]) -> npt.NDArray[np.int64]:
        """(K, 2) (row, col) cells from the start to ``goal`` inclusive.

        Raises:
            PlannerError: the goal is not reachable.
        """
        h, w = self.distance.shape
        gi, gj = int(goal[0]), int(goal[1])
        if not (0 <= gi < h and 0 <= gj < w) or not np.isfinite(self.distance[gi, gj]):
            raise PlannerError(f"goal cell {goal} is not reachable from {self.start_cell}")
        start = self.start_cell[0] * w + self.start_cell[1]
        node = gi * w + gj
        nodes = [node]
        while node != start:
            node = int(self.predecessors[node])
            if node < 0:
                raise PlannerError(f"broken predecessor chain to goal cell {goal}")
            nodes.append(node)
        flat = np.asarray(nodes[::-1], dtype=np.int64)
        return np.stack([flat // w, flat % w], axis=-1)


def _graph(traversable: npt.NDArray[np.bool_], resolution: float, corner_cutting: bool):
    h, w = traversable.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, weights = [], [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = traversable[max(0, -di) : h - max(0, di), max(0, -dj) : w - max(0, dj)]
        src = idx[max(0, -di) : h - max(0, di), max(0, -dj) : w - max(0, dj)]
        b = traversable[max(0, di) : h + min(0, di) or h, max(0, dj) : w + min(0, dj) or w]
        dst = idx[max(0, di) : h + min(0, di) or h, max(0, dj) : w + min(0, dj) or w]
        ok = a & b
        if di and dj and not corner_cutting:
            # The two orthogonal neighbours of a diagonal step must be traversable too.
            c1 = traversable[max(0, di) : h + min(0, di) or h, max(0, -dj) : w - max(0, dj)]
            c2 = traversable[max(0, -di) : h - max(0, di), max(0, dj) : w + min(0, dj) or w]
            ok &= c1 & c2
        rows.append(src[ok])
        cols.append(dst[ok])
        weights.append(np.full(int(ok.sum()), resolution * (_SQRT2 if di and dj else 1.0)))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(weights)
    return coo_matrix((v, (r, c)), shape=(h * w, h * w)).tocsr()


def nearest_traversable(grid: PlanningGrid, cell: npt.ArrayLike) -> tuple[int, int]:
    """The traversable cell closest (Euclidean, in cells) to ``cell``.

    Raises:
        PlannerError: no cell is traversable.
    """
    if not grid.traversable.any():
        raise PlannerError("no traversable cell in the occupancy slice (nothing known free)")
    cell = np.asarray(cell, dtype=np.int64)
    h, w = grid.shape
    ci, cj = int(np.clip(cell[0], 0, h - 1)), int(np.clip(cell[1], 0, w - 1))
    if grid.traversable[ci, cj]:
        return ci, cj
    _, (ii, jj) = ndimage.distance_transform_edt(~grid.traversable, return_indices=True)
    return int(ii[ci, cj]), int(jj[ci, cj])


def shortest_paths(
    grid: PlanningGrid,
    start_xy: npt.ArrayLike,
    *,
    corner_cutting: bool = False,
    snap_radius: float = 2.0,
) -> ShortestPaths:
    """Dijkstra (scipy.sparse.csgraph) from the start position to every traversable cell.

    Edges join 8-neighbours that are both traversable, weighted by their centre distance
    (res or sqrt(2) res); a diagonal step also needs both orthogonal neighbours traversable
    unless ``corner_cutting``.

    Args:
        grid: traversability.
        start_xy: (2,) start position, m.
        corner_cutting: allow diagonal steps past a blocked corner.
        snap_radius: if the start cell is not traversable (the body is inside the dilation
            margin), search from the nearest traversable cell when it is at most this many
            metres away.

    Raises:
        PlannerError: the start is outside the grid or farther than ``snap_radius`` from any
            traversable cell.
    """
    start_xy = np.asarray(start_xy, dtype=np.float64)[:2]
    cell = grid.world_to_cell(start_xy)
    if not grid.inside(cell):
        raise PlannerError(
            f"start {start_xy.tolist()} m is outside the occupancy slice "
            f"(origin {grid.origin.tolist()}, {grid.shape} cells of {grid.resolution} m)"
        )
    si, sj = nearest_traversable(grid, cell)
    gap = float(np.hypot(si - cell[0], sj - cell[1])) * grid.resolution
    if gap > snap_radius:
        raise PlannerError(
            f"start {start_xy.tolist()} m is {gap:.2f} m from known free space "
            f"(snap radius {snap_radius} m)"
        )
    graph = _graph(grid.traversable, grid.resolution, corner_cutting)
    h, w = grid.shape
    dist, pred = dijkstra(graph, directed=False, indices=si * w + sj, return_predecessors=True)
    return ShortestPaths((si, sj), dist.reshape(h, w), pred.astype(np.int32))


def supercover_cells(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """(K, 2) every cell the segment from ``a`` to ``b`` touches (continuous (row, col)).

    Exact supercover: cells crossed, plus both side cells where the segment passes exactly
    through a cell corner.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    d = b - a
    ts = [np.array([0.0, 1.0])]
    crossings = []
    for axis in (0, 1):
        if abs(d[axis]) > 1e-12:
            lo, hi = sorted((a[axis], b[axis]))
            k = np.arange(np.floor(lo) + 1, np.ceil(hi))
            t = (k - a[axis]) / d[axis]
            t = t[(t > 0) & (t < 1)]
            ts.append(t)
            crossings.append(t)
        else:
            crossings.append(np.empty(0))
    t_all = np.unique(np.concatenate(ts))
    mids = 0.5 * (t_all[:-1] + t_all[1:]) if t_all.size > 1 else np.array([0.0])
    pts = a[None, :] + mids[:, None] * d[None, :]
    cells = [np.floor(pts).astype(np.int64), np.floor(a).astype(np.int64)[None]]
    cells.append(np.floor(b).astype(np.int64)[None])
    # Corners: a crossing of a row line and a column line at the same parameter.
    if crossings[0].size and crossings[1].size:
        diff = np.abs(crossings[0][:, None] - crossings[1][None, :])
        ti = crossings[0][np.any(diff < 1e-9, axis=1)]
        if ti.size:
            corner = np.rint(a[None, :] + ti[:, None] * d[None, :]).astype(np.int64)
            for oi, oj in ((-1, -1), (-1, 0), (0, -1), (0, 0)):
                cells.append(corner + np.array([oi, oj]))
    out = np.unique(np.concatenate(cells, axis=0), axis=0)
    return out


def line_of_sight(traversable: npt.NDArray[np.bool_], a: npt.ArrayLike, b: npt.ArrayLike) -> bool:
    """Whether every cell the segment a -> b (continuous (row, col)) touches is traversable."""
    cells = supercover_cells(a, b)
    h, w = traversable.shape
    if (cells < 0).any() or (cells[:, 0] >= h).any() or (cells[:, 1] >= w).any():
        return False
    return bool(traversable[cells[:, 0], cells[:, 1]].all())


def shortcut(
    traversable: npt.NDArray[np.bool_], points: npt.NDArray[np.float64]
) -> npt.NDArray[np.int64]:
    """Greedy string pulling: indices of the points kept as waypoints.

    From each kept point, the next kept one is the farthest point of the chain that is still
    in line of sight through an unbroken run of visible points.

    Args:
        traversable: (H, W) mask.
        points: (K, 2) continuous (row, col) chain, consecutive points mutually visible.

    Returns:
        (L,) increasing indices into ``points``, first 0 and last K - 1.
    """
    n = len(points)
    if n <= 2:
        return np.arange(n)
    keep = [0]
    anchor = 0
    while anchor < n - 1:
        j = anchor + 1
        while j + 1 < n and line_of_sight(traversable, points[anchor], points[j + 1]):
            j += 1
        keep.append(j)
        anchor = j
    return np.asarray(keep, dtype=np.int64)


class Path2D(NamedTuple):
    """A shortcut path through traversable space."""

    waypoints: npt.NDArray[np.float64]
    """(L, 2) xy, m; first = the start position, last = the goal cell centre."""
    cells: npt.NDArray[np.int64]
    """(K, 2) the Dijkstra cell path (row, col)."""
    length: float
    """Length of the shortcut path, m."""
    dijkstra_length: float
    """Length of the cell path from the start cell, m."""


def plan_path(
    grid: PlanningGrid, paths: ShortestPaths, start_xy: npt.ArrayLike, goal: tuple[int, int]
) -> Path2D:
    """Cell path from Dijkstra, shortcut to waypoints with line-of-sight checks.

    Args:
        grid: traversability.
        paths: Dijkstra result from ``start_xy``.
        start_xy: (2,) actual start, m (kept as the first waypoint).
        goal: (row, col) goal cell.

    Raises:
        PlannerError: the goal is not reachable.
    """
    cells = paths.cell_path(goal)
    start_xy = np.asarray(start_xy, dtype=np.float64)[:2]
    chain = np.concatenate(
        [grid.world_to_continuous(start_xy)[None], cells.astype(np.float64) + 0.5], axis=0
    )
    if np.allclose(chain[0], chain[1]):
        chain = chain[1:]
    if len(chain) == 1:
        chain = np.concatenate([chain, chain], axis=0)
    keep = shortcut(grid.traversable, chain)
    pts = chain[keep]
    xy = np.stack(
        [
            grid.origin[0] + pts[:, 1] * grid.resolution,
            grid.origin[1] + pts[:, 0] * grid.resolution,
        ],
        axis=-1,
    )
    length = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    return Path2D(xy, cells, length, float(paths.distance[goal[0], goal[1]]))
