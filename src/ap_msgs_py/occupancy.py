"""nav_msgs/OccupancyGrid <-> GridMap (an int8 grid with origin and resolution).

Values follow nav_msgs: -1 unknown, 0 free, 100 occupied (1..99 are occupancy
probabilities in percent). ``data[i, j]`` is the cell of row ``i`` (y) and column ``j`` (x);
cell (0, 0)'s corner is at ``origin``; the grid is axis-aligned with ``map``.
"""

from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from geometry_msgs.msg import Point, Pose, Quaternion
from nav_msgs.msg import MapMetaData, OccupancyGrid

from ap_msgs_py.errors import fail
from ap_msgs_py.stamps import StampLike, make_header, to_stamp

UNKNOWN = -1
"""Cell value of unobserved space."""
FREE = 0
"""Cell value of known free space."""
OCCUPIED = 100
"""Cell value of occupied space."""

ORIENTATION_TOL = 1e-9
"""Largest accepted deviation of the grid origin's quaternion from identity."""


@dataclass(frozen=True)
class GridMap:
    """A 2-D occupancy grid slice of the world (``data`` is a read-only view)."""

    data: npt.NDArray[np.int8]
    """(H, W) int8 cell values in [-1, 100]; row i = y, column j = x."""
    resolution: float
    """Cell edge length, metres (> 0)."""
    origin: npt.NDArray[np.float64]
    """(3,) xyz of the outer corner of cell (0, 0) in the map frame, metres."""
    height: float | None = None
    """z of the slice, metres; None means ``origin[2]``. The message carries a single z, so
    it must equal ``origin[2]``."""

    def __post_init__(self) -> None:
        raw = np.asarray(self.data)
        if raw.ndim != 2:
            raise fail("GridMap.data", "shape (H, W)", raw.shape)
        if raw.dtype.kind not in "iu":
            raise fail("GridMap.data", "an integer array (int8 values -1..100)", raw.dtype)
        if raw.size and (raw.min() < -1 or raw.max() > 100):
            bad = np.argwhere((raw < -1) | (raw > 100))[0]
            raise fail(
                f"GridMap.data[{bad[0]}, {bad[1]}]",
                "a value in [-1, 100]",
                int(raw[bad[0], bad[1]]),
            )
        data = raw.view() if raw.dtype == np.int8 else raw.astype(np.int8)
        data.flags.writeable = False
        res = float(self.resolution)
        if not (np.isfinite(res) and res > 0):
            raise fail("GridMap.resolution", "a finite cell size > 0 m", self.resolution)
        origin = np.array(self.origin, dtype=np.float64)
        if origin.shape != (3,) or not np.isfinite(origin).all():
            raise fail("GridMap.origin", "3 finite values (x, y, z) in metres", origin.tolist())
        origin.flags.writeable = False
        height = float(origin[2]) if self.height is None else float(self.height)
        if height != origin[2]:
            raise fail(
                "GridMap.height",
                f"origin[2] = {origin[2]!r} (an OccupancyGrid carries one z)",
                self.height,
            )
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "resolution", res)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "height", height)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) cells."""
        return (int(self.data.shape[0]), int(self.data.shape[1]))

    def world_to_cell(self, xy: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Return the (row, col) indices of the cells containing world points.

        Args:
            xy: (..., 2) x, y in metres (map frame).

        Returns:
            (..., 2) int64 (i, j) = (row from y, column from x); may lie outside the grid
            (check with :meth:`contains`).
        """
        p = np.asarray(xy, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise fail("xy", "shape (..., 2)", p.shape)
        j = np.floor((p[..., 0] - self.origin[0]) / self.resolution)
        i = np.floor((p[..., 1] - self.origin[1]) / self.resolution)
        return np.stack([i, j], axis=-1).astype(np.int64)

    def cell_to_world(self, ij: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Return the world x, y (metres) of cell centres.

        Args:
            ij: (..., 2) (row, col) indices.

        Returns:
            (..., 2) float64 x, y of the centres.
        """
        c = np.asarray(ij)
        if c.shape[-1:] != (2,):
            raise fail("ij", "shape (..., 2)", c.shape)
        c = c.astype(np.float64)
        x = self.origin[0] + (c[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (c[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def contains(self, ij: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Return (...,) whether (row, col) indices ``ij`` (..., 2) lie inside the grid."""
        c = np.asarray(ij)
        if c.shape[-1:] != (2,):
            raise fail("ij", "shape (..., 2)", c.shape)
        h, w = self.shape
        return (c[..., 0] >= 0) & (c[..., 0] < h) & (c[..., 1] >= 0) & (c[..., 1] < w)


def grid_to_occupancy(grid: GridMap, stamp: StampLike, frame_id: str = "map") -> OccupancyGrid:
    """Return a GridMap as a nav_msgs/OccupancyGrid (``map_load_time`` = ``stamp``)."""
    if not isinstance(grid, GridMap):
        raise fail("grid", "a GridMap", type(grid).__name__)
    h, w = grid.shape
    o = grid.origin
    info = MapMetaData(
        map_load_time=to_stamp(stamp),
        resolution=grid.resolution,
        width=w,
        height=h,
        origin=Pose(
            position=Point(x=float(o[0]), y=float(o[1]), z=float(o[2])),
            orientation=Quaternion(w=1.0),
        ),
    )
    data = array.array("b")
    data.frombytes(np.ascontiguousarray(grid.data).reshape(-1))
    msg = OccupancyGrid(header=make_header(stamp, frame_id), info=info)
    msg.data = data
    return msg


def occupancy_to_grid(msg: OccupancyGrid) -> GridMap:
    """Return a nav_msgs/OccupancyGrid as a GridMap; ``data`` aliases ``msg.data``.

    ``resolution`` (float32 on the wire) is read as the shortest decimal with the same
    float32 value, so 0.2 reads back as 0.2.

    Raises:
        MsgError: ``len(data) != width * height``, non-positive resolution, a rotated origin,
            or values outside [-1, 100].
    """
    info = msg.info
    h, w = int(info.height), int(info.width)
    if len(msg.data) != h * w:
        raise fail(
            "OccupancyGrid.data",
            f"{h * w} cells (info.height {h} * info.width {w})",
            len(msg.data),
        )
    q = info.origin.orientation
    deviation = np.abs([q.x, q.y, q.z, abs(q.w) - 1.0])
    if not (deviation <= ORIENTATION_TOL).all():  # NaN fails too
        raise fail(
            "OccupancyGrid.info.origin.orientation",
            "identity (x, y, z, w) = (0, 0, 0, 1): grids are axis-aligned with the map",
            [q.x, q.y, q.z, q.w],
        )
    if not (np.isfinite(info.resolution) and info.resolution > 0):
        raise fail("OccupancyGrid.info.resolution", "a finite cell size > 0 m", info.resolution)
    data = np.frombuffer(msg.data, dtype=np.int8) if h * w else np.zeros(0, np.int8)
    if data.size and (data.min() < -1 or data.max() > 100):
        bad = int(np.flatnonzero((data < -1) | (data > 100))[0])
        raise fail(f"OccupancyGrid.data[{bad}]", "a value in [-1, 100]", int(data[bad]))
    p = info.origin.position
    # The wire type is float32: take the shortest decimal that float32 maps to the same
    # value, so a 0.2 m grid reads back as 0.2 (not 0.20000000298...) after transport.
    resolution = float(str(np.float32(info.resolution)))
    return GridMap(data=data.reshape(h, w), resolution=resolution, origin=(p.x, p.y, p.z))


__all__ = [
    "FREE",
    "OCCUPIED",
    "ORIENTATION_TOL",
    "UNKNOWN",
    "GridMap",
    "grid_to_occupancy",
    "occupancy_to_grid",
]
