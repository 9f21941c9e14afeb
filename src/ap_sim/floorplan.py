"""Floor plans: rooms as rectangles, turned into walls with doorways, floors and ceilings.

A ``FloorPlan`` holds named rooms as axis-aligned rectangles on wall centre lines, which must
not overlap (they need not fill the bounding rectangle: what no room covers is outside).
Every boundary between two rooms, or between a room and the outside, becomes a full-height
wall, except between rooms declared open to each other (zones of one open-plan space).
``connect`` puts a doorway in the wall two rooms share; partitions (full-height spurs or low
half walls) and pillars can be added anywhere.

``build_structure`` turns the plan into boxes with the properties the free-space test and
the ray caster rely on: walls never overlap (at a junction one wall owns the square where
they meet and the other stops at its face), doorways are gaps with a lintel above, and
floors and ceilings are split into rectangles that end at the wall faces, so the inside of
every wall is a closed solid. It returns the keep-out zones furniture must avoid: in front
of each doorway, along open boundaries and half walls, around pillars.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ap_sim.building import MeshBuilder, Placer, jitter_color
from ap_sim.errors import SimError
from ap_sim.scene import PATTERN_PLASTER, PATTERN_WOOD, Room

_EPS = 1e-6

DOOR_CLEARANCE = 1.1
"""Depth of the keep-out zone on both sides of a doorway, metres (as in the apartment)."""
DOOR_SIDE_CLEARANCE = 0.2
"""Keep-out beyond each side of a doorway along its wall, metres."""
OPEN_CLEARANCE = 0.7
"""Depth of the keep-out zone on both sides of an open boundary between zones, metres."""
DOOR_END_MARGIN = 0.35
"""Least distance from a doorway's edge to the end of its wall segment (centre lines), m."""


@dataclass(frozen=True)
class Door:
    """A doorway: an opening from the floor to the door height in a full-height wall."""

    axis: int
    """0: the wall runs along x (at y = ``line``); 1: along y (at x = ``line``)."""
    line: float
    """The wall's centre-line coordinate, metres."""
    center: float
    """Centre of the opening along the wall, metres."""
    width: float
    """Width of the opening, metres."""


@dataclass(frozen=True)
class Wall:
    """A straight wall segment on a centre line."""

    axis: int
    """0: runs along x at y = ``line``; 1: runs along y at x = ``line``."""
    line: float
    """Centre-line coordinate across the wall, metres."""
    start: float
    """Start along the wall, metres (on the centre line of a meeting wall, if any)."""
    end: float
    """End along the wall, metres (> ``start``)."""
    top: float | None = None
    """Height of the wall's top, metres; None: up to the ceiling."""


@dataclass(frozen=True)
class PlanRoom:
    """A room (or a zone of an open-plan space) of a floor plan."""

    name: str
    """Unique room name, e.g. "office_2"."""
    kind: str
    """What the room is (selects floor style and furnishing), e.g. "bedroom"."""
    lo: tuple[float, float]
    """(x, y) min corner on wall centre lines, metres."""
    hi: tuple[float, float]
    """(x, y) max corner on wall centre lines, metres."""


class FloorPlan:
    """Rooms, doorways, open boundaries, partitions and pillars of one storey.

    Args:
        width: extent along x (wall centre lines), metres.
        depth: extent along y (wall centre lines), metres.
    """

    def __init__(self, width: float, depth: float) -> None:
        self.width = float(width)
        self.depth = float(depth)
        self.rooms: list[PlanRoom] = []
        self.doors: list[Door] = []
        self.open_pairs: set[frozenset[str]] = set()
        self.partitions: list[Wall] = []
        self.pillars: list[tuple[tuple[float, float], tuple[float, float]]] = []

    def room(self, name: str) -> PlanRoom:
        """The room called ``name``."""
        for r in self.rooms:
            if r.name == name:
                return r
        raise SimError(f"floor plan has no room '{name}'")

    def add_room(self, name: str, kind: str, lo, hi) -> PlanRoom:
        """Add a room with corners ``lo`` and ``hi`` (wall centre lines).

        Args:
            name: unique name.
            kind: what the room is (floor style and furnishing).
            lo: (x, y) min corner, metres.
            hi: (x, y) max corner, metres.

        Returns:
            The room.
        """
        if any(r.name == name for r in self.rooms):
            raise SimError(f"floor plan already has a room '{name}'")
        lo_t = (float(lo[0]), float(lo[1]))
        hi_t = (float(hi[0]), float(hi[1]))
        if hi_t[0] - lo_t[0] < 1.0 or hi_t[1] - lo_t[1] < 1.0:
            raise SimError(f"room '{name}' is smaller than 1 x 1 m: {lo_t} .. {hi_t}")
        room = PlanRoom(name, kind, lo_t, hi_t)
        self.rooms.append(room)
        return room

    def shared_edge(self, a: str, b: str) -> tuple[int, float, float, float] | None:
        """The boundary two rooms share: (wall axis, line, start, end), or None."""
        ra, rb = self.room(a), self.room(b)
        for ax in (0, 1):  # ax: the axis the shared wall runs along
            across = 1 - ax
            for p, q in ((ra, rb), (rb, ra)):
                if abs(p.hi[across] - q.lo[across]) < _EPS:
                    s = max(p.lo[ax], q.lo[ax])
                    e = min(p.hi[ax], q.hi[ax])
                    if e - s > _EPS:
                        return ax, p.hi[across], s, e
        return None

    def connect(self, a: str, b: str, width: float, rng: np.random.Generator,
                where: float | None = None) -> Door:
        """A doorway in the wall rooms ``a`` and ``b`` share.

        Args:
            a: one room.
            b: the other room.
            width: opening width, metres.
            rng: draws the position along the wall.
            where: fixed position in [0, 1] along the admissible stretch instead of a random
                one.

        Returns:
            The doorway.
        """
        edge = self.shared_edge(a, b)
        if edge is None:
            raise SimError(f"rooms '{a}' and '{b}' share no wall for a doorway")
        ax, line, s, e = edge
        lo_c = s + DOOR_END_MARGIN + width / 2
        hi_c = e - DOOR_END_MARGIN - width / 2
        if hi_c < lo_c:
            raise SimError(
                f"the wall between '{a}' and '{b}' ({e - s:.2f} m) is too short for a "
                f"{width:.2f} m doorway"
            )
        u = float(rng.uniform()) if where is None else float(where)
        door = Door(ax, float(line), lo_c + u * (hi_c - lo_c), float(width))
        self.doors.append(door)
        return door

    def open_between(self, a: str, b: str) -> None:
        """No wall between rooms ``a`` and ``b`` (zones of one open space)."""
        if self.shared_edge(a, b) is None:
            raise SimError(f"rooms '{a}' and '{b}' do not touch")
        self.open_pairs.add(frozenset((a, b)))

    def add_partition(self, axis: int, line: float, start: float, end: float,
                      top: float | None = None) -> None:
        """A wall segment of its own (a spur or a half wall), e.g. on an open boundary.

        Args:
            axis: 0 along x at y = ``line``; 1 along y at x = ``line``.
            line: centre-line coordinate, metres.
            start: start along the wall, metres.
            end: end along the wall, metres.
            top: height of its top, metres; None: full height.
        """
        if end - start < 0.2:
            raise SimError(f"partition from {start} to {end} is shorter than 0.2 m")
        self.partitions.append(Wall(int(axis), float(line), float(start), float(end), top))

    def add_pillar(self, lo, hi) -> None:
        """A floor-to-ceiling pillar with footprint ``lo`` .. ``hi`` (x, y), metres."""
        self.pillars.append(((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))))

    def mirrored_x(self) -> FloorPlan:
        """The same plan reflected in the vertical line x = width / 2."""
        W = self.width
        out = FloorPlan(self.width, self.depth)
        for r in self.rooms:
            out.rooms.append(PlanRoom(r.name, r.kind, (W - r.hi[0], r.lo[1]),
                                      (W - r.lo[0], r.hi[1])))
        for d in self.doors:
            out.doors.append(
                Door(d.axis, d.line, W - d.center, d.width) if d.axis == 0
                else Door(d.axis, W - d.line, d.center, d.width)
            )
        out.open_pairs = set(self.open_pairs)
        for p in self.partitions:
            out.partitions.append(
                Wall(0, p.line, W - p.end, W - p.start, p.top) if p.axis == 0
                else Wall(1, W - p.line, p.start, p.end, p.top)
            )
        out.pillars = [((W - hi[0], lo[1]), (W - lo[0], hi[1])) for lo, hi in self.pillars]
        return out

    # Walls from the room rectangles.

    def _grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid lines of all room corners and the room index owning each cell (-1: none)."""
        xs = _unique([v for r in self.rooms for v in (r.lo[0], r.hi[0])])
        ys = _unique([v for r in self.rooms for v in (r.lo[1], r.hi[1])])
        cx, cy = (xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2
        owner = np.full((len(cx), len(cy)), -1, np.int64)
        for k, r in enumerate(self.rooms):
            inside = ((cx[:, None] > r.lo[0]) & (cx[:, None] < r.hi[0])
                      & (cy[None, :] > r.lo[1]) & (cy[None, :] < r.hi[1]))
            if np.any(inside & (owner >= 0)):
                other = self.rooms[int(owner[inside][owner[inside] >= 0][0])].name
                raise SimError(f"rooms '{r.name}' and '{other}' overlap")
            owner[inside] = k
        return xs, ys, owner

    def boundaries(self) -> tuple[list[Wall], list[Wall]]:
        """Room boundaries on centre lines: (walls, open boundaries), collinear pieces merged."""
        xs, ys, owner = self._grid()
        open_idx = {
            frozenset(i for i, r in enumerate(self.rooms) if r.name in pair)
            for pair in self.open_pairs
        }
        walls: list[tuple[int, float, float, float]] = []
        opens: list[tuple[int, float, float, float]] = []
        nx, ny = owner.shape
        for k in range(nx + 1):  # vertical lines x = xs[k]: walls along y
            for j in range(ny):
                left = owner[k - 1, j] if k > 0 else -1
                right = owner[k, j] if k < nx else -1
                if left != right:
                    seg = (1, float(xs[k]), float(ys[j]), float(ys[j + 1]))
                    (opens if frozenset((left, right)) in open_idx else walls).append(seg)
        for j in range(ny + 1):  # horizontal lines y = ys[j]: walls along x
            for i in range(nx):
                below = owner[i, j - 1] if j > 0 else -1
                above = owner[i, j] if j < ny else -1
                if below != above:
                    seg = (0, float(ys[j]), float(xs[i]), float(xs[i + 1]))
                    (opens if frozenset((below, above)) in open_idx else walls).append(seg)
        return _merge(walls), _merge(opens)


def _unique(values) -> np.ndarray:
    """Sorted coordinates with near-duplicates (closer than 1 um) merged."""
    v = np.sort(np.asarray(values, np.float64))
    keep = np.concatenate([[True], np.diff(v) > _EPS])
    return v[keep]


def _merge(segs, top: float | None = None) -> list[Wall]:
    """Merge touching collinear segments (axis, line, start, end) into walls."""
    out: list[Wall] = []
    for seg in sorted(segs):
        ax, line, s, e = seg
        if out and out[-1].axis == ax and abs(out[-1].line - line) < _EPS and \
                s <= out[-1].end + _EPS:
            last = out.pop()
            out.append(Wall(ax, last.line, last.start, max(last.end, e), top))
        else:
            out.append(Wall(ax, line, s, e, top))
    return out


def _subtract(start: float, end: float, cuts: list[tuple[float, float]]):
    """The parts of [start, end] outside every cut interval."""
    pieces = [(start, end)]
    for c0, c1 in sorted(cuts):
        nxt = []
        for a, b in pieces:
            if c1 <= a + _EPS or c0 >= b - _EPS:
                nxt.append((a, b))
                continue
            if c0 > a + _EPS:
                nxt.append((a, c0))
            if c1 < b - _EPS:
                nxt.append((c1, b))
        pieces = nxt
    return pieces


@dataclass(frozen=True)
class Structure:
    """What ``build_structure`` made, for furnishing the rooms."""

    rooms: tuple[Room, ...]
    """The scene's rooms (boxes from floor to ceiling)."""
    keepout: tuple[tuple[np.ndarray, np.ndarray], ...]
    """Footprints furniture must not take: before doorways, along open boundaries and half
    walls, around pillars."""
    inner: Mapping[str, tuple[tuple[float, float], tuple[float, float]]]
    """Room name -> its floor inside the walls (centre-line rectangle inset by half a wall)."""

    def placer(self, name: str) -> Placer:
        """A ``Placer`` for room ``name`` that respects the keep-out zones."""
        return Placer(self.inner[name], list(self.keepout))


def build_structure(
    b: MeshBuilder,
    rng: np.random.Generator,
    plan: FloorPlan,
    height: float,
    door_height: float,
    thickness: float,
    floor_styles: Mapping[str, tuple[tuple[float, float, float], int]],
    wall_color=(0.86, 0.84, 0.78),
) -> Structure:
    """Add the plan's walls, doorways, pillars, floors and ceiling to ``b``.

    Objects: one "walls" object (walls, partitions, pillars), one floor per room
    ("<room>/floor") and one "ceiling".

    Args:
        b: the mesh builder.
        rng: draws the colour jitter.
        plan: the floor plan.
        height: ceiling height, metres.
        door_height: height of doorway openings, metres.
        thickness: wall thickness, metres.
        floor_styles: room kind -> (floor colour, pattern); kinds not listed get wood.
        wall_color: base colour of the walls.

    Returns:
        The rooms, keep-out zones and inner rectangles.
    """
    t, H = float(thickness), float(height)
    walls, opens = plan.boundaries()
    walls = walls + list(plan.partitions)

    def top(w: Wall) -> float:
        return H if w.top is None else float(w.top)

    def touches(w: Wall, line: float, at: float) -> bool:
        """Whether wall ``w`` lies on ``line`` and spans position ``at`` (ends included)."""
        return abs(w.line - line) < _EPS and w.start - _EPS <= at <= w.end + _EPS

    xw = [w for w in walls if w.axis == 0]
    yw = [w for w in walls if w.axis == 1]
    # Walls along x own the junction squares: extend their ends into a meeting wall along y
    # (or stop at its face when that wall is the taller one).
    ext: list[Wall] = []
    for w in xw:
        s, e = w.start, w.end
        for end, sign in ((w.start, -1.0), (w.end, 1.0)):
            meet = [q for q in yw if touches(q, end, w.line)]
            if meet:
                shift = t / 2 if top(w) >= max(top(q) for q in meet) else -t / 2
                if sign < 0:
                    s = end - shift
                else:
                    e = end + shift
        ext.append(Wall(0, w.line, s, e, w.top))
    # Walls along y stop at the faces of the walls along x they meet.
    pieces: list[Wall] = list(ext)
    for w in yw:
        cuts = []
        for q in ext:
            if not (q.start <= w.line - t / 2 + _EPS and q.end >= w.line + t / 2 - _EPS):
                continue
            if not w.start - t / 2 - _EPS <= q.line <= w.end + t / 2 + _EPS:
                continue
            if top(q) < top(w):
                raise SimError(
                    f"a wall along y at x = {w.line:.2f} meets a lower wall along x at "
                    f"y = {q.line:.2f}; put the taller wall along x"
                )
            cuts.append((q.line - t / 2, q.line + t / 2))
        for a, c in _subtract(w.start, w.end, cuts):
            pieces.append(Wall(1, w.line, a, c, w.top))

    color = jitter_color(rng, wall_color, 0.05)
    wall_id = b.new_object("wall", "walls")
    floor_boxes: list[tuple[float, float, float, float]] = []  # touch the floor
    ceil_boxes: list[tuple[float, float, float, float]] = []  # touch the ceiling
    used = [False] * len(plan.doors)

    def emit(ax: int, line: float, a: float, c: float, z0: float, z1: float) -> None:
        if ax == 0:
            lo, hi = (a, line - t / 2), (c, line + t / 2)
        else:
            lo, hi = (line - t / 2, a), (line + t / 2, c)
        b.box(wall_id, [*lo, z0], [*hi, z1], color, PATTERN_PLASTER)
        if z0 <= _EPS:
            floor_boxes.append((lo[0], lo[1], hi[0], hi[1]))
        if z1 >= H - _EPS:
            ceil_boxes.append((lo[0], lo[1], hi[0], hi[1]))

    for w in sorted(pieces, key=lambda w: (w.axis, w.line, w.start)):
        z1 = top(w)
        doors = [
            (k, d) for k, d in enumerate(plan.doors)
            if d.axis == w.axis and abs(d.line - w.line) < _EPS and w.start < d.center < w.end
        ]
        x = w.start
        for k, d in sorted(doors, key=lambda kd: kd[1].center):
            d0, d1 = d.center - d.width / 2, d.center + d.width / 2
            if top(w) < H or d0 < x + 0.02 or d1 > w.end - 0.02:
                raise SimError(
                    f"doorway at {d.center:.2f} (width {d.width:.2f}) does not fit its wall "
                    f"{w.start:.2f}..{w.end:.2f} at {'xy'[1 - w.axis]} = {w.line:.2f}"
                )
            emit(w.axis, w.line, x, d0, 0.0, z1)
            emit(w.axis, w.line, d0, d1, door_height, H)  # lintel
            used[k] = True
            x = d1
        emit(w.axis, w.line, x, w.end, 0.0, z1)
    if not all(used):
        d = plan.doors[used.index(False)]
        raise SimError(f"doorway at {d.center:.2f} on line {d.line:.2f} lies in no wall")
    for lo, hi in plan.pillars:
        b.box(wall_id, [*lo, 0.0], [*hi, H], color, PATTERN_PLASTER)
        floor_boxes.append((lo[0], lo[1], hi[0], hi[1]))
        ceil_boxes.append((lo[0], lo[1], hi[0], hi[1]))

    # Floors and ceilings: the rooms' area minus what stands on the floor (or hangs from the
    # ceiling), split into rectangles on the grid of all their edges.
    rects = [(r.lo[0], r.lo[1], r.hi[0], r.hi[1]) for r in plan.rooms]
    xs, ys, floor_owner, ceil_owner = _cover(rects, floor_boxes, ceil_boxes)
    for k, r in enumerate(plan.rooms):
        fid = b.new_object("floor", f"{r.name}/floor")
        fcolor, pat = floor_styles.get(r.kind, ((0.55, 0.42, 0.3), PATTERN_WOOD))
        fcolor = jitter_color(rng, fcolor, 0.04)
        for x0, y0, x1, y1 in _rectangles(floor_owner == k, xs, ys):
            b.quad_up(fid, (x0, y0), (x1, y1), 0.0, fcolor, pat)
    cid = b.new_object("ceiling", "ceiling")
    for x0, y0, x1, y1 in _rectangles(ceil_owner >= 0, xs, ys):
        b.quad_up(cid, (x0, y0), (x1, y1), H, (0.92, 0.92, 0.9), PATTERN_PLASTER, down=True)

    # Keep-out zones for furniture.
    keep: list[tuple[np.ndarray, np.ndarray]] = []
    for d in plan.doors:
        a0 = d.center - d.width / 2 - DOOR_SIDE_CLEARANCE
        a1 = d.center + d.width / 2 + DOOR_SIDE_CLEARANCE
        keep.append(_strip(d.axis, d.line, a0, a1, DOOR_CLEARANCE))
    for o in opens:
        covered = [(p.start, p.end) for p in plan.partitions
                   if p.axis == o.axis and abs(p.line - o.line) < _EPS and p.top is None]
        for a, c in _subtract(o.start, o.end, covered):
            keep.append(_strip(o.axis, o.line, a - 0.2, c + 0.2, OPEN_CLEARANCE))
    for p in plan.partitions:
        if p.top is not None:  # nothing against a half wall (no pictures above it)
            keep.append(_strip(p.axis, p.line, p.start, p.end, t / 2 + 0.25))
    for lo, hi in plan.pillars:
        keep.append((np.array(lo) - 0.6, np.array(hi) + 0.6))
    rooms = tuple(
        Room(r.name, np.array([[r.lo[0], r.lo[1], 0.0], [r.hi[0], r.hi[1], H]]))
        for r in plan.rooms
    )
    inner = {
        r.name: ((r.lo[0] + t / 2, r.lo[1] + t / 2), (r.hi[0] - t / 2, r.hi[1] - t / 2))
        for r in plan.rooms
    }
    return Structure(rooms, tuple(keep), inner)


def _strip(axis: int, line: float, start: float, end: float, half: float):
    """Footprint of a strip along a wall line, ``half`` deep on both sides."""
    if axis == 0:
        return np.array([start, line - half]), np.array([end, line + half])
    return np.array([line - half, start]), np.array([line + half, end])


def _cover(rects, floor_boxes, ceil_boxes):
    """Grid of every rectangle edge; per cell the room owning it under floor and ceiling.

    Returns:
        xs, ys grid lines and two (nx, ny) arrays: the index of the room whose floor (or
        ceiling) covers the cell, -1 where a wall, partition or pillar stands (or no room).
    """
    boxes = list(rects) + list(floor_boxes) + list(ceil_boxes)
    xs = _unique([v for r in boxes for v in (r[0], r[2])])
    ys = _unique([v for r in boxes for v in (r[1], r[3])])
    cx, cy = (xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2

    def mask(r) -> np.ndarray:
        return ((cx[:, None] > r[0]) & (cx[:, None] < r[2])
                & (cy[None, :] > r[1]) & (cy[None, :] < r[3]))

    owner = np.full((len(cx), len(cy)), -1, np.int64)
    for k, r in enumerate(rects):
        owner[mask(r) & (owner < 0)] = k
    floor, ceil = owner.copy(), owner.copy()
    for r in floor_boxes:
        floor[mask(r)] = -1
    for r in ceil_boxes:
        ceil[mask(r)] = -1
    return xs, ys, floor, ceil


def _rectangles(cells: np.ndarray, xs: np.ndarray, ys: np.ndarray):
    """Cover the True cells of an (nx, ny) grid with few, large rectangles (x0, y0, x1, y1).

    Each rectangle is grown from the first cell not yet covered, as far as the True cells
    allow (along x then y, or y then x, whichever is larger), and may overlap those before:
    a room's floor then has no seam across its open area (a ray exactly on a seam between
    two triangles of different pieces could slip through), only where it meets a doorway's
    threshold.
    """
    out = []
    todo = cells.copy()
    nx, ny = cells.shape

    def grow(i: int, j: int, x_first: bool) -> tuple[int, int, int, int]:
        i0 = i1 = i
        j0 = j1 = j

        def fits(a0: int, a1: int, b0: int, b1: int) -> bool:
            return 0 <= a0 and a1 < nx and 0 <= b0 and b1 < ny and \
                bool(cells[a0:a1 + 1, b0:b1 + 1].all())

        for axis in ((0, 1) if x_first else (1, 0)):
            if axis == 0:
                while fits(i0 - 1, i1, j0, j1):
                    i0 -= 1
                while fits(i0, i1 + 1, j0, j1):
                    i1 += 1
            else:
                while fits(i0, i1, j0 - 1, j1):
                    j0 -= 1
                while fits(i0, i1, j0, j1 + 1):
                    j1 += 1
        return i0, i1, j0, j1

    def area(r: tuple[int, int, int, int]) -> float:
        return float((xs[r[1] + 1] - xs[r[0]]) * (ys[r[3] + 1] - ys[r[2]]))

    while todo.any():
        i, j = (int(v) for v in np.argwhere(todo)[0])
        i0, i1, j0, j1 = max(grow(i, j, True), grow(i, j, False), key=area)
        todo[i0:i1 + 1, j0:j1 + 1] = False
        out.append((float(xs[i0]), float(ys[j0]), float(xs[i1 + 1]), float(ys[j1 + 1])))
    return out


__all__ = [
    "DOOR_CLEARANCE",
    "DOOR_END_MARGIN",
    "DOOR_SIDE_CLEARANCE",
    "OPEN_CLEARANCE",
    "Door",
    "FloorPlan",
    "PlanRoom",
    "Structure",
    "Wall",
    "build_structure",
]
