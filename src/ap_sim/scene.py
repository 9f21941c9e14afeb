"""The one scene type: a triangle mesh with colour, semantics, rooms and ground truth.

A scene is a static triangle mesh in the ``map`` frame (z up, metres). Every face carries
an object id; every object a class id; ``class_names[i]`` names class ``i`` and class 0 is
"none". Colour comes either from per-vertex colours (real scans such as Replica) or from a
per-face base colour modulated by a deterministic procedural pattern evaluated at the 3-D
hit point, so colour varies across a wall or a rug at centimetre scale.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ap_sim.distance import MeshDistance
from ap_sim.errors import SimError
from ap_sim.raycast import Raycaster

DEFAULT_BODY_RADIUS = 0.2
"""Default radius of the flying body for collision checks and free space, metres."""

MAX_BODY_RADIUS = 0.5
"""Largest body radius the scene's distance queries answer exactly, metres."""

# Procedural pattern kinds (``Scene.face_pattern``).
PATTERN_FLAT = 0
"""No modulation: the base colour as is."""
PATTERN_PLASTER = 1
"""Fine mottled noise at 1-8 cm scale (walls, ceilings)."""
PATTERN_WOOD = 2
"""Grain stripes of about 1.5 cm with slow warp (floors, furniture)."""
PATTERN_TILES = 3
"""30 cm tiles with dark grout and per-tile tint (bathroom, kitchen floors)."""
PATTERN_FABRIC = 4
"""Woven 6 mm check plus 4 cm tint noise (sofas, beds, pillows)."""
PATTERN_RUG = 5
"""Coloured concentric bands of 8 cm with weave (rugs)."""
N_PATTERNS = 6


class SceneObject(NamedTuple):
    """One entry of the object table.

    Attributes:
        id: object id, as stored in ``Scene.face_object``.
        class_id: semantic class id (index into ``Scene.class_names``).
        class_name: ``Scene.class_names[class_id]``.
        name: human-readable unique name, e.g. "bedroom/bed_0".
        centroid: (3,) centre of the object's axis-aligned box, metres.
        aabb: (2, 3) min and max corner of the object's axis-aligned box, metres.
    """

    id: int
    class_id: int
    class_name: str
    name: str
    centroid: npt.NDArray[np.float64]
    aabb: npt.NDArray[np.float64]


class Room(NamedTuple):
    """A named axis-aligned room box.

    Attributes:
        name: room name, e.g. "kitchen".
        box: (2, 3) min and max corner, metres (floor to ceiling, wall centre lines).
    """

    name: str
    box: npt.NDArray[np.float64]


class FreeSpace(NamedTuple):
    """Ground-truth free space of a horizontal slice.

    Attributes:
        free: (H, W) bool, row = y, column = x; True where a sphere of ``radius`` centred at
            the cell centre at ``height`` touches no surface and the cell lies in the open
            space of the scene: straight down it meets the front of a surface (a floor, not
            the inside of a solid), straight up nothing or the front of a surface.
        origin: (3,) x, y, z of cell (0, 0)'s corner, metres (z = ``height``).
        resolution: cell edge, metres.
        height: height of the slice, metres.
        radius: body radius, metres.
    """

    free: npt.NDArray[np.bool_]
    origin: npt.NDArray[np.float64]
    resolution: float
    height: float
    radius: float

    def cell_centers(self) -> npt.NDArray[np.float64]:
        """Cell centres.

        Returns:
            (H, W, 3) world coordinates of every cell centre, metres.
        """
        h, w = self.free.shape
        xs = self.origin[0] + (np.arange(w) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(h) + 0.5) * self.resolution
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx, gy, np.full_like(gx, self.height)], axis=-1)

    def world_to_cell(self, xy: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Cells containing world points.

        Args:
            xy: (..., 2) or (..., 3) world coordinates, metres.

        Returns:
            (..., 2) integer (row, column) indices (may lie outside the grid).
        """
        p = np.asarray(xy, dtype=np.float64)[..., :2]
        col = np.floor((p[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((p[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.stack([row, col], axis=-1)


@dataclass(frozen=True, eq=False)
class Scene:
    """A static, semantically labelled triangle mesh in the ``map`` frame."""

    vertices: npt.NDArray[np.float64]
    """(V, 3) vertex positions, metres."""
    faces: npt.NDArray[np.int32]
    """(F, 3) vertex indices of each triangle (counter-clockwise seen from outside)."""
    face_object: npt.NDArray[np.int32]
    """(F,) object id of each face, -1 where the face belongs to no object."""
    objects: tuple[SceneObject, ...]
    """The object table (every id in ``face_object`` except -1 appears here once)."""
    class_names: tuple[str, ...]
    """Class names; ``class_names[0] == "none"``."""
    face_color: npt.NDArray[np.float32]
    """(F, 3) base colour of each face, linear RGB in [0, 1] (ignored with vertex colours)."""
    face_pattern: npt.NDArray[np.uint8]
    """(F,) procedural pattern kind of each face (``PATTERN_*``)."""
    vertex_color: npt.NDArray[np.float32] | None = None
    """(V, 3) per-vertex colours in [0, 1], interpolated across faces, or None."""
    rooms: tuple[Room, ...] = ()
    """Named room boxes (used for test viewpoints and the spawn point)."""
    name: str = "scene"
    """Scene name for logs and files."""

    def __post_init__(self) -> None:
        v, f = self.vertices, self.faces
        n_f = len(f)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise SimError(f"scene vertices must be (V, 3) with V > 0; got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or n_f == 0:
            raise SimError(f"scene faces must be (F, 3) with F > 0; got {f.shape}")
        if f.min() < 0 or f.max() >= len(v):
            raise SimError(
                f"scene face indices must lie in [0, {len(v)}); got [{f.min()}, {f.max()}]"
            )
        if not np.all(np.isfinite(v)):
            raise SimError("scene vertices contain NaN or inf")
        for label, arr, shape in (
            ("face_object", self.face_object, (n_f,)),
            ("face_color", self.face_color, (n_f, 3)),
            ("face_pattern", self.face_pattern, (n_f,)),
        ):
            if arr.shape != shape:
                raise SimError(f"scene {label} must have shape {shape}; got {arr.shape}")
        if self.vertex_color is not None and self.vertex_color.shape != v.shape:
            raise SimError(
                f"scene vertex_color must have shape {v.shape}; got {self.vertex_color.shape}"
            )
        if self.face_pattern.max() >= N_PATTERNS:
            raise SimError(
                f"scene face_pattern values must be < {N_PATTERNS}; got {self.face_pattern.max()}"
            )
        if not self.class_names or self.class_names[0] != "none":
            raise SimError(f"class_names[0] must be 'none'; got {self.class_names[:1]}")
        ids = [o.id for o in self.objects]
        if len(set(ids)) != len(ids):
            raise SimError("object ids in the object table must be unique")
        for o in self.objects:
            if not 0 <= o.class_id < len(self.class_names):
                raise SimError(
                    f"object {o.id} ('{o.name}') has class id {o.class_id}; expected one of "
                    f"0..{len(self.class_names) - 1}"
                )
        used = np.unique(self.face_object)
        missing = np.setdiff1d(used[used >= 0], np.asarray(ids, dtype=np.int64))
        if len(missing):
            raise SimError(
                f"face_object refers to object ids missing from the object table: "
                f"{missing[:10].tolist()}"
            )

    @cached_property
    def bounds(self) -> npt.NDArray[np.float64]:
        """(2, 3) min and max corner of all vertices, metres."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @cached_property
    def face_class(self) -> npt.NDArray[np.uint16]:
        """(F,) class id of each face (0 for faces of no object)."""
        if not self.objects:
            return np.zeros(len(self.faces), np.uint16)
        ids = np.asarray([o.id for o in self.objects], dtype=np.int64)
        lut = np.zeros(int(ids.max()) + 2, np.uint16)
        lut[ids] = [o.class_id for o in self.objects]
        # Index -1 (no object) reads the last entry, which stays 0.
        return lut[self.face_object]

    @cached_property
    def face_normals(self) -> npt.NDArray[np.float32]:
        """(F, 3) unit normals of the faces (zero for degenerate faces)."""
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return (n / np.where(norm > 0, norm, 1.0)).astype(np.float32)

    @cached_property
    def raycaster(self) -> Raycaster:
        """Embree ray queries against this scene (two threads)."""
        return Raycaster(self.vertices, self.faces, threads=2)

    @cached_property
    def distance(self) -> MeshDistance:
        """Exact point-to-surface distances up to ``MAX_BODY_RADIUS``."""
        return MeshDistance(self.vertices, self.faces, max_radius=MAX_BODY_RADIUS)

    def object_by_id(self, object_id: int) -> SceneObject:
        """Look an object up by id.

        Args:
            object_id: an id from the object table.

        Returns:
            The object.
        """
        for o in self.objects:
            if o.id == object_id:
                return o
        raise SimError(f"scene '{self.name}' has no object with id {object_id}")

    def base_color(
        self,
        face: npt.NDArray[np.integer],
        u: npt.NDArray[np.floating],
        v: npt.NDArray[np.floating],
    ) -> npt.NDArray[np.float32]:
        """Colour before the procedural pattern: interpolated vertex colour or face colour.

        Args:
            face: (N,) index of the hit face (all valid).
            u: (N,) barycentric coordinate of the face's vertex 1.
            v: (N,) barycentric coordinate of the face's vertex 2.

        Returns:
            (N, 3) float32 colour in [0, 1].
        """
        if self.vertex_color is None:
            return self.face_color[face]
        fv = self.faces[face]
        u = np.asarray(u, np.float32)[:, None]
        v = np.asarray(v, np.float32)[:, None]
        vc = self.vertex_color
        return (1.0 - u - v) * vc[fv[:, 0]] + u * vc[fv[:, 1]] + v * vc[fv[:, 2]]

    def surface_color(
        self,
        face: npt.NDArray[np.integer],
        u: npt.NDArray[np.floating],
        v: npt.NDArray[np.floating],
        points: npt.NDArray[np.floating],
    ) -> npt.NDArray[np.float32]:
        """Unshaded surface colour at hit points.

        Args:
            face: (N,) index of the hit face (all valid).
            u: (N,) barycentric coordinate of the face's vertex 1.
            v: (N,) barycentric coordinate of the face's vertex 2.
            points: (N, 3) hit points, metres.

        Returns:
            (N, 3) float32 colour in [0, 1].
        """
        return apply_pattern(self.base_color(face, u, v), self.face_pattern[face], points)

    def free_space(
        self,
        height: float,
        resolution: float = 0.05,
        radius: float = DEFAULT_BODY_RADIUS,
    ) -> FreeSpace:
        """Ground-truth free space of the slice at ``height`` for a sphere of ``radius``.

        Args:
            height: slice height, metres.
            resolution: cell edge, metres.
            radius: body radius, metres, at most ``MAX_BODY_RADIUS``.

        Returns:
            The free-space grid covering the scene bounds in x and y.
        """
        if not 0 < radius <= MAX_BODY_RADIUS:
            raise SimError(f"free-space radius must lie in (0, {MAX_BODY_RADIUS}]; got {radius}")
        if not resolution > 0:
            raise SimError(f"free-space resolution must be > 0; got {resolution}")
        lo, hi = self.bounds
        w = max(1, int(np.ceil((hi[0] - lo[0]) / resolution)))
        h = max(1, int(np.ceil((hi[1] - lo[1]) / resolution)))
        origin = np.array([lo[0], lo[1], height], dtype=np.float64)
        grid = FreeSpace(np.zeros((h, w), bool), origin, float(resolution), float(height),
                         float(radius))
        pts = grid.cell_centers().reshape(-1, 3)
        clear = self.distance.distance(pts) > radius
        inside = np.zeros(len(pts), bool)
        cand = np.flatnonzero(clear)
        if len(cand):
            p = pts[cand]
            down = self.raycaster.intersect(p, np.tile([0.0, 0.0, -1.0], (len(p), 1)))
            up = self.raycaster.intersect(p, np.tile([0.0, 0.0, 1.0], (len(p), 1)))
            n = self.face_normals
            # Below: a surface seen from its front (a floor, not the inside of a solid box).
            floor = (down.face >= 0) & (n[down.face, 2] > 0)
            # Above: nothing (an open-top scene) or a surface seen from its front.
            roof = (up.face < 0) | (n[up.face, 2] < 0)
            inside[cand] = floor & roof
        return grid._replace(free=(clear & inside).reshape(h, w))


_LUT_BITS = 6
_LUT_N = 1 << _LUT_BITS
"""Pattern tables are periodic lattices of 64^3 cells."""
_FINE_CELL = 0.005
"""Cell of the fine pattern table, metres (period 64 x 5 mm = 32 cm)."""
_COARSE_CELL = 0.08
"""Cell of the coarse brightness table, metres (period 64 x 8 cm = 5.12 m)."""
_PERIOD = _LUT_N * _FINE_CELL
_COARSE_STRENGTH = np.array([0.0, 0.16, 0.12, 0.10, 0.14, 0.10], np.float32)
"""Depth of the coarse (8 cm to metres) brightness variation per pattern kind."""


def _hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic hash of integer lattice points to [0, 1)."""
    h = (
        ix.astype(np.int64) * 73856093
        ^ iy.astype(np.int64) * 19349663
        ^ iz.astype(np.int64) * 83492791
        ^ salt * 2654435761
    ) & 0xFFFFFFFF
    h = (h ^ (h >> 13)) * 1274126177 & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).astype(np.float32) / np.float32(0x1000000)


def _cell_noise(p: np.ndarray, scale: float, salt: int, period: float) -> np.ndarray:
    """Value noise on cells of ``scale`` metres, periodic with ``period`` (a multiple)."""
    n = int(round(period / scale))
    q = np.floor(p / scale + 1e-6).astype(np.int64) % n
    return _hash01(q[:, 0], q[:, 1], q[:, 2], salt)


def _pattern_factors(kind: int, q: np.ndarray) -> np.ndarray:
    """RGB colour factors of one pattern at points of one period cube (N, 3) -> (N, 3)."""
    n = len(q)
    P = _PERIOD
    two_pi = np.float32(2 * np.pi)
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    rgb = np.ones((n, 3), np.float32)
    if kind == PATTERN_PLASTER:
        f = (
            0.10 * (_cell_noise(q, 0.005, 1, P) - 0.5)
            + 0.14 * (_cell_noise(q, 0.02, 2, P) - 0.5)
            + 0.12 * (_cell_noise(q, 0.08, 3, P) - 0.5)
        )
        rgb *= (1.0 + f)[:, None]
    elif kind == PATTERN_WOOD:
        s = x + 0.6 * y + 0.2 * z
        warp = 0.004 * np.sin(two_pi * (3 * y + x) / P)
        grain = 0.5 + 0.5 * np.sin(two_pi * (s + warp) / 0.016)
        plank = _cell_noise(np.stack([np.zeros_like(x), y, z], 1), 0.16, 4, P)
        f = 0.18 * (grain - 0.5) + 0.16 * (plank - 0.5)
        rgb *= (1.0 + f)[:, None]
    elif kind == PATTERN_TILES:
        d = [np.minimum(np.mod(c, P), P - np.mod(c, P)) for c in (x, y, z)]
        grout = (d[0] < 0.004) | (d[1] < 0.004)
        speck = _cell_noise(q, 0.01, 6, P) - 0.5
        rgb *= (1.0 + 0.1 * speck)[:, None]
        rgb[grout] *= 0.45
    elif kind == PATTERN_FABRIC:
        a = np.sin(two_pi * (x + z) / 0.01)
        b = np.sin(two_pi * (y - z) / 0.01)
        f = 0.08 * a * b + 0.12 * (_cell_noise(q, 0.04, 7, P) - 0.5)
        rgb *= (1.0 + f)[:, None]
    elif kind == PATTERN_RUG:
        r = np.maximum(np.abs(x - P / 2), np.abs(y - P / 2))
        band = np.floor(r / 0.04).astype(np.int64) % 3
        shift = np.array([[1.0, 1.0, 1.0], [1.25, 0.8, 0.7], [0.7, 0.9, 1.3]], np.float32)
        weave = 0.08 * np.sin(two_pi * x / 0.01) * np.sin(two_pi * y / 0.01)
        rgb *= shift[band] * (1.0 + weave)[:, None]
    return rgb.astype(np.float32)


@lru_cache(maxsize=1)
def _pattern_tables() -> tuple[np.ndarray, np.ndarray]:
    """The fine RGB factor table (N_PATTERNS * 64^3, 3) and the coarse one (64^3,)."""
    g = (np.arange(_LUT_N) + 0.5) * _FINE_CELL
    gx, gy, gz = np.meshgrid(g, g, g, indexing="ij")
    q = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    fine = np.concatenate([_pattern_factors(k, q) for k in range(N_PATTERNS)])
    c = (np.arange(_LUT_N) + 0.5) * _COARSE_CELL
    cx, cy, cz = np.meshgrid(c, c, c, indexing="ij")
    cq = np.stack([cx.ravel(), cy.ravel(), cz.ravel()], axis=1)
    coarse = _cell_noise(cq, _COARSE_CELL, 11, _LUT_N * _COARSE_CELL) - np.float32(0.5)
    return fine, coarse.astype(np.float32)


_GRAY_KINDS = tuple(k for k in range(N_PATTERNS) if k != PATTERN_RUG)
"""Pattern kinds whose fine factor is the same in all three channels (all but the rug)."""


@lru_cache(maxsize=1)
def _pattern_lookup_tables() -> tuple[np.ndarray, np.ndarray]:
    """The pattern tables in the form the camera's fast path reads (same values, other layout).

    Returns:
        fine_gray: (N_PATTERNS * 64^3,) float32 channel 0 of the fine table; for every kind
            but ``PATTERN_RUG`` all three channels equal it (checked here).
        coarse_gain: (N_PATTERNS * 64^3,) float32 ``1 + _COARSE_STRENGTH[kind] * coarse``
            at ``kind * 64^3 + coarse index``, the same float32 operations as
            :func:`apply_pattern`, tabulated per kind.
    """
    fine, coarse = _pattern_tables()
    per_kind = fine.reshape(N_PATTERNS, -1, 3)
    for k in _GRAY_KINDS:
        if not (np.array_equal(per_kind[k, :, 0], per_kind[k, :, 1])
                and np.array_equal(per_kind[k, :, 0], per_kind[k, :, 2])):
            raise AssertionError(f"pattern {k}: fine factors differ between channels")
    fine_gray = np.ascontiguousarray(fine[:, 0])
    gain = np.concatenate([1.0 + _COARSE_STRENGTH[k] * coarse for k in range(N_PATTERNS)])
    return fine_gray, gain.astype(np.float32, copy=False)


def _lattice_index(points: np.ndarray, cell: float) -> np.ndarray:
    q = np.floor(points * np.float32(1.0 / cell)).astype(np.int32) & (_LUT_N - 1)
    return (q[:, 0] << (2 * _LUT_BITS)) | (q[:, 1] << _LUT_BITS) | q[:, 2]


def apply_pattern(
    base: npt.NDArray[np.float32],
    pattern: npt.NDArray[np.integer],
    points: npt.NDArray[np.floating],
) -> npt.NDArray[np.float32]:
    """Modulate base colours by a deterministic procedural pattern at 3-D points.

    The patterns are tabulated once on a periodic 5 mm lattice (period 32 cm) and
    modulated by coarse 8 cm value noise (period 5.12 m), so evaluating them costs two
    table look-ups per point.

    Args:
        base: (N, 3) base colours in [0, 1].
        pattern: (N,) pattern kind per point (``PATTERN_*``).
        points: (N, 3) world points, metres.

    Returns:
        (N, 3) float32 colours in [0, 1].
    """
    base = np.asarray(base, dtype=np.float32)
    kind = np.asarray(pattern, dtype=np.int32)
    if len(kind) == 0 or not kind.any():
        return np.clip(base, 0.0, 1.0)
    fine, coarse = _pattern_tables()
    p = np.asarray(points, dtype=np.float32)
    idx = _lattice_index(p, _FINE_CELL) + (kind << (3 * _LUT_BITS))
    out = base * fine[idx]
    out *= (1.0 + _COARSE_STRENGTH[kind] * coarse[_lattice_index(p, _COARSE_CELL)])[:, None]
    np.clip(out, 0.0, 1.0, out=out)
    return out


def make_object(
    object_id: int,
    class_id: int,
    class_names: tuple[str, ...],
    name: str,
    vertices: npt.NDArray[np.floating],
) -> SceneObject:
    """Build an object-table entry from the vertices of the object's faces.

    Args:
        object_id: the object's id.
        class_id: its class id.
        class_names: the scene's class names.
        name: its name.
        vertices: (M, 3) vertices of its faces, metres (M > 0).

    Returns:
        The entry, with centroid and aabb of the vertices.
    """
    pts = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        raise SimError(f"object {object_id} ('{name}') has no faces")
    aabb = np.stack([pts.min(axis=0), pts.max(axis=0)])
    return SceneObject(
        int(object_id), int(class_id), class_names[class_id], name, aabb.mean(axis=0), aabb
    )


__all__ = [
    "DEFAULT_BODY_RADIUS",
    "MAX_BODY_RADIUS",
    "N_PATTERNS",
    "PATTERN_FABRIC",
    "PATTERN_FLAT",
    "PATTERN_PLASTER",
    "PATTERN_RUG",
    "PATTERN_TILES",
    "PATTERN_WOOD",
    "FreeSpace",
    "Room",
    "Scene",
    "SceneObject",
    "apply_pattern",
    "make_object",
]
