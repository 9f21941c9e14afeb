"""Procedural multi-room apartments, deterministic by seed.

The layout is a hallway across the apartment with rooms on both sides (living room and
kitchen on one side; bedroom, bathroom and office on the other), joined by doorways. Walls,
floors, ceilings and furniture are boxes or compositions of boxes (beds with headboards,
tables with legs, shelves with books), each face with a base colour and a procedural
pattern. Tall furniture stands against walls and away from doorways, so the free space at
flight height connects every room; small objects stand on tables and shelves, and some hide
behind sofas, beds and cabinets or in corners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ap_sim.errors import SimError
from ap_sim.scene import (
    PATTERN_FABRIC,
    PATTERN_FLAT,
    PATTERN_PLASTER,
    PATTERN_RUG,
    PATTERN_TILES,
    PATTERN_WOOD,
    Room,
    Scene,
    make_object,
)

CLASS_NAMES: tuple[str, ...] = (
    "none", "wall", "floor", "ceiling", "bed", "sofa", "chair", "table", "cabinet", "shelf",
    "plant", "lamp", "tv", "toilet", "sink", "bathtub", "desk", "fridge", "rug", "pillow",
    "book", "vase", "monitor", "oven", "nightstand", "wardrobe", "picture", "bottle", "bowl",
    "towel", "clock", "stool", "armchair", "counter", "basket",
)
"""Class names of generated apartments; index = class id."""

_CID = {name: i for i, name in enumerate(CLASS_NAMES)}

_BOX_FACES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # -z
        [4, 5, 6], [4, 6, 7],  # +z
        [0, 1, 5], [0, 5, 4],  # -y
        [3, 7, 6], [3, 6, 2],  # +y
        [0, 4, 7], [0, 7, 3],  # -x
        [1, 2, 6], [1, 6, 5],  # +x
    ],
    dtype=np.int32,
)


@dataclass(frozen=True)
class ApartmentConfig:
    """Size and proportions of a generated apartment."""

    width: float = 10.0
    """Extent along x, metres (wall centre lines)."""
    depth: float = 10.0
    """Extent along y, metres (wall centre lines)."""
    ceiling_min: float = 2.5
    """Smallest ceiling height, metres."""
    ceiling_max: float = 3.0
    """Largest ceiling height, metres."""
    hallway_width: float = 1.4
    """Width of the hallway, metres."""
    door_width_min: float = 0.8
    """Narrowest doorway, metres."""
    door_width_max: float = 1.2
    """Widest doorway, metres."""
    door_height: float = 2.1
    """Height of doorways, metres."""
    wall_thickness: float = 0.1
    """Thickness of every wall, metres."""

    def __post_init__(self) -> None:
        if self.width < 6.0 or self.depth < 6.0:
            raise SimError(
                f"apartment width and depth must be >= 6 m to hold five rooms and a hallway; "
                f"got {self.width} x {self.depth}"
            )
        if not 2.2 <= self.ceiling_min <= self.ceiling_max:
            raise SimError(
                f"ceiling heights must satisfy 2.2 <= min <= max; got {self.ceiling_min}, "
                f"{self.ceiling_max}"
            )
        if not 0.9 <= self.hallway_width <= self.depth / 3:
            raise SimError(
                f"hallway_width must lie in [0.9, depth/3]; got {self.hallway_width}"
            )
        if not 0.6 <= self.door_width_min <= self.door_width_max <= 2.0:
            raise SimError(
                f"door widths must satisfy 0.6 <= min <= max <= 2; got "
                f"{self.door_width_min}, {self.door_width_max}"
            )
        if not 1.9 <= self.door_height < self.ceiling_min:
            raise SimError(
                f"door_height must lie in [1.9, ceiling_min); got {self.door_height}"
            )
        if not 0.02 <= self.wall_thickness <= 0.3:
            raise SimError(f"wall_thickness must lie in [0.02, 0.3]; got {self.wall_thickness}")


class _Builder:
    """Accumulates boxes into one mesh with per-face object, colour and pattern."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.verts: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.face_obj: list[np.ndarray] = []
        self.face_col: list[np.ndarray] = []
        self.face_pat: list[np.ndarray] = []
        self.n_verts = 0
        self.objects: list[tuple[int, int, str]] = []
        self.names: set[str] = set()

    def new_object(self, class_name: str, name: str) -> int:
        oid = len(self.objects) + 1
        base, k = name, 0
        while name in self.names:
            k += 1
            name = f"{base}_{k}"
        self.names.add(name)
        self.objects.append((oid, _CID[class_name], name))
        return oid

    def box(self, oid: int, lo, hi, color, pattern: int, skip_bottom: bool = False) -> None:
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if np.any(hi - lo <= 0):
            raise SimError(f"degenerate box {lo} .. {hi}")
        x0, y0, z0 = lo
        x1, y1, z1 = hi
        v = np.array(
            [
                [x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1],
            ]
        )
        f = _BOX_FACES[2:] if skip_bottom else _BOX_FACES
        self.verts.append(v)
        self.faces.append(f + self.n_verts)
        self.n_verts += 8
        n = len(f)
        self.face_obj.append(np.full(n, oid, np.int32))
        self.face_col.append(np.tile(np.asarray(color, np.float32), (n, 1)))
        self.face_pat.append(np.full(n, pattern, np.uint8))

    def quad_up(self, oid: int, lo, hi, z: float, color, pattern: int, down=False) -> None:
        """A horizontal rectangle at height z facing up (or down)."""
        x0, y0 = lo
        x1, y1 = hi
        v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
        f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
        if down:
            f = f[:, ::-1]
        self.verts.append(v)
        self.faces.append(f + self.n_verts)
        self.n_verts += 4
        self.face_obj.append(np.full(2, oid, np.int32))
        self.face_col.append(np.tile(np.asarray(color, np.float32), (2, 1)))
        self.face_pat.append(np.full(2, pattern, np.uint8))

    def build(self, rooms: tuple[Room, ...], name: str) -> Scene:
        verts = np.concatenate(self.verts)
        faces = np.concatenate(self.faces).astype(np.int32)
        face_obj = np.concatenate(self.face_obj)
        objects = []
        for oid, cid, oname in self.objects:
            fv = faces[face_obj == oid].ravel()
            objects.append(make_object(oid, cid, CLASS_NAMES, oname, verts[fv]))
        return Scene(
            vertices=verts,
            faces=faces,
            face_object=face_obj,
            objects=tuple(objects),
            class_names=CLASS_NAMES,
            face_color=np.concatenate(self.face_col),
            face_pattern=np.concatenate(self.face_pat),
            rooms=rooms,
            name=name,
        )


def _jitter_color(rng: np.random.Generator, rgb, amount: float = 0.08) -> np.ndarray:
    c = np.asarray(rgb, np.float64) + rng.uniform(-amount, amount, 3)
    return np.clip(c, 0.03, 0.97)


class _Placer:
    """Rejection sampling of rectangular footprints inside one room."""

    def __init__(self, rect, keepout: list[tuple[np.ndarray, np.ndarray]]) -> None:
        self.lo = np.asarray(rect[0], np.float64)
        self.hi = np.asarray(rect[1], np.float64)
        self.taken: list[tuple[np.ndarray, np.ndarray]] = list(keepout)

    def free(self, lo, hi, gap: float = 0.05) -> bool:
        if np.any(lo < self.lo - 1e-9) or np.any(hi > self.hi + 1e-9):
            return False
        return all(
            not (np.all(lo < t_hi + gap) and np.all(hi > t_lo - gap)) for t_lo, t_hi in self.taken
        )

    def take(self, lo, hi) -> None:
        self.taken.append((np.asarray(lo, np.float64), np.asarray(hi, np.float64)))

    def against_wall(self, rng, size, wall: str | None = None, tries: int = 60, gap=0.0,
                     offset: float = 0.0):
        """Footprint of ``size`` (along wall, depth) against a wall; returns lo, hi, wall."""
        walls = ["s", "n", "w", "e"] if wall is None else [wall]
        along, dep = size
        for _ in range(tries):
            w = walls[int(rng.integers(len(walls)))]
            room = self.hi - self.lo
            if (w in ("s", "n") and (room[0] < along or room[1] < dep + offset)) or (
                w in ("w", "e") and (room[1] < along or room[0] < dep + offset)
            ):
                continue  # the footprint does not fit along this wall of a small room
            if w in ("s", "n"):
                sx, sy = along, dep
                x = rng.uniform(self.lo[0], self.hi[0] - sx)
                y = self.lo[1] + offset if w == "s" else self.hi[1] - sy - offset
            else:
                sx, sy = dep, along
                y = rng.uniform(self.lo[1], self.hi[1] - sy)
                x = self.lo[0] + offset if w == "w" else self.hi[0] - sx - offset
            lo = np.array([x, y])
            hi = lo + [sx, sy]
            if self.free(lo, hi, gap):
                self.take(lo, hi)
                return lo, hi, w
        return None

    def anywhere(self, rng, size, tries: int = 60, margin: float = 0.5):
        sx, sy = size
        for _ in range(tries):
            room = self.hi - self.lo - 2 * margin
            if room[0] < sx or room[1] < sy:
                return None
            x = rng.uniform(self.lo[0] + margin, self.hi[0] - margin - sx)
            y = rng.uniform(self.lo[1] + margin, self.hi[1] - margin - sy)
            lo = np.array([x, y])
            hi = lo + [sx, sy]
            if self.free(lo, hi, 0.1):
                self.take(lo, hi)
                return lo, hi
        return None


_WOOD = (0.55, 0.38, 0.22)
_DARK_WOOD = (0.35, 0.23, 0.14)
_WHITE = (0.9, 0.9, 0.88)
_METAL = (0.7, 0.72, 0.75)


def _toward_center(lo, hi, wall: str) -> tuple[int, float]:
    """Axis and sign pointing from a wall-placed footprint into the room."""
    return {"s": (1, 1.0), "n": (1, -1.0), "w": (0, 1.0), "e": (0, -1.0)}[wall]


def _bed(b: _Builder, rng, pl: _Placer, room: str) -> None:
    spot = pl.against_wall(rng, (1.6, 2.1), gap=0.05)
    if spot is None:
        return
    lo, hi, wall = spot
    oid = b.new_object("bed", f"{room}/bed")
    b.box(oid, [*lo, 0.0], [*hi, 0.3], _jitter_color(rng, _WOOD), PATTERN_WOOD)
    b.box(oid, [lo[0] + 0.03, lo[1] + 0.03, 0.3], [hi[0] - 0.03, hi[1] - 0.03, 0.52],
          _jitter_color(rng, (0.8, 0.8, 0.85)), PATTERN_FABRIC)
    ax, sgn = _toward_center(lo, hi, wall)
    hb_lo, hb_hi = np.array([*lo, 0.0]), np.array([*hi, 1.05])
    if sgn > 0:
        hb_hi[ax] = lo[ax] + 0.06
    else:
        hb_lo[ax] = hi[ax] - 0.06
    b.box(oid, hb_lo, hb_hi, _jitter_color(rng, _DARK_WOOD), PATTERN_WOOD)
    # Two pillows near the headboard.
    other = 1 - ax
    for k in range(2):
        pid = b.new_object("pillow", f"{room}/pillow")
        p_lo = np.array([*lo, 0.52])
        p_hi = np.array([*hi, 0.66])
        span = hi[other] - lo[other]
        p_lo[other] = lo[other] + 0.08 + k * span / 2
        p_hi[other] = p_lo[other] + span / 2 - 0.16
        if sgn > 0:
            p_lo[ax], p_hi[ax] = lo[ax] + 0.1, lo[ax] + 0.45
        else:
            p_lo[ax], p_hi[ax] = hi[ax] - 0.45, hi[ax] - 0.1
        b.box(pid, p_lo, p_hi, _jitter_color(rng, (0.9, 0.85, 0.7)), PATTERN_FABRIC)
    # A basket on the floor hidden between the bed's foot and nothing: beside the bed, low.
    n_lo = lo.copy()
    n_hi = hi.copy()
    n_lo[other] = hi[other] + 0.05
    n_hi[other] = n_lo[other] + 0.45
    if sgn > 0:
        n_lo[ax], n_hi[ax] = lo[ax], lo[ax] + 0.4
    else:
        n_lo[ax], n_hi[ax] = hi[ax] - 0.4, hi[ax]
    if pl.free(n_lo, n_hi):
        pl.take(n_lo, n_hi)
        nid = b.new_object("nightstand", f"{room}/nightstand")
        b.box(nid, [*n_lo, 0.0], [*n_hi, 0.55], _jitter_color(rng, _WOOD), PATTERN_WOOD)
        lid = b.new_object("lamp", f"{room}/table_lamp")
        c = (n_lo + n_hi) / 2
        b.box(lid, [c[0] - 0.03, c[1] - 0.03, 0.55], [c[0] + 0.03, c[1] + 0.03, 0.8],
              _METAL, PATTERN_FLAT)
        b.box(lid, [c[0] - 0.12, c[1] - 0.12, 0.8], [c[0] + 0.12, c[1] + 0.12, 0.98],
              _jitter_color(rng, (0.95, 0.9, 0.7)), PATTERN_FABRIC)


def _table(b: _Builder, rng, pl: _Placer, room: str, cls: str, size, height, chairs: int,
           items: tuple[str, ...]) -> None:
    spot = pl.anywhere(rng, size, margin=0.6)
    if spot is None:
        return
    lo, hi = spot
    oid = b.new_object(cls, f"{room}/{cls}")
    color = _jitter_color(rng, _WOOD)
    b.box(oid, [*lo, height - 0.04], [*hi, height], color, PATTERN_WOOD)
    for x in (lo[0] + 0.03, hi[0] - 0.08):
        for y in (lo[1] + 0.03, hi[1] - 0.08):
            b.box(oid, [x, y, 0.0], [x + 0.05, y + 0.05, height - 0.04], color, PATTERN_WOOD)
    # Chairs around it.
    sides = [(0, -1), (0, 1), (1, -1), (1, 1)]
    order = rng.permutation(4)
    placed = 0
    for s in order:
        if placed >= chairs:
            break
        ax, sgn = sides[s]
        c = (lo + hi) / 2
        c_lo = c - 0.22
        c_hi = c + 0.22
        if sgn < 0:
            c_hi[ax] = lo[ax] + 0.1
            c_lo[ax] = c_hi[ax] - 0.44
        else:
            c_lo[ax] = hi[ax] - 0.1
            c_hi[ax] = c_lo[ax] + 0.44
        if not pl.free(c_lo, c_hi, gap=-0.12):
            continue
        pl.take(c_lo, c_hi)
        _chair(b, rng, room, c_lo, c_hi, ax, sgn)
        placed += 1
    _items_on(b, rng, room, lo, hi, height, items)


def _chair(b: _Builder, rng, room: str, lo, hi, ax: int, sgn: float) -> None:
    oid = b.new_object("chair", f"{room}/chair")
    color = _jitter_color(rng, _DARK_WOOD)
    b.box(oid, [*lo, 0.42], [*hi, 0.46], color, PATTERN_WOOD)
    for x in (lo[0], hi[0] - 0.04):
        for y in (lo[1], hi[1] - 0.04):
            b.box(oid, [x, y, 0.0], [x + 0.04, y + 0.04, 0.42], color, PATTERN_WOOD)
    back_lo, back_hi = np.array([*lo, 0.46]), np.array([*hi, 0.9])
    if sgn < 0:  # chair on the low side faces +ax: back on its low side
        back_hi[ax] = lo[ax] + 0.04
    else:
        back_lo[ax] = hi[ax] - 0.04
    b.box(oid, back_lo, back_hi, color, PATTERN_WOOD)


def _items_on(b: _Builder, rng, room: str, lo, hi, z: float, items: tuple[str, ...]) -> None:
    """Small objects on a horizontal surface lo..hi at height z."""
    sizes = {
        "vase": (0.12, 0.12, 0.28), "bowl": (0.22, 0.22, 0.08), "bottle": (0.07, 0.07, 0.3),
        "book": (0.22, 0.16, 0.05), "monitor": (0.55, 0.06, 0.35), "plant": (0.2, 0.2, 0.35),
        "basket": (0.3, 0.25, 0.2), "clock": (0.2, 0.08, 0.2),
    }
    colors = {
        "vase": (0.2, 0.4, 0.7), "bowl": (0.85, 0.5, 0.2), "bottle": (0.2, 0.6, 0.3),
        "book": (0.7, 0.15, 0.15), "monitor": (0.08, 0.08, 0.1), "plant": (0.2, 0.55, 0.2),
        "basket": (0.7, 0.55, 0.3), "clock": (0.9, 0.9, 0.8),
    }
    used: list[tuple[np.ndarray, np.ndarray]] = []
    for item in items:
        sx, sy, sz = sizes[item]
        for _ in range(30):
            x = rng.uniform(lo[0] + 0.05, hi[0] - 0.05 - sx)
            y = rng.uniform(lo[1] + 0.05, hi[1] - 0.05 - sy)
            a, c = np.array([x, y]), np.array([x + sx, y + sy])
            clear = all(
                not (np.all(a < u_hi + 0.05) and np.all(c > u_lo - 0.05)) for u_lo, u_hi in used
            )
            if clear:
                used.append((a, c))
                oid = b.new_object(item, f"{room}/{item}")
                pat = PATTERN_FLAT if item == "monitor" else PATTERN_PLASTER
                if item == "plant":
                    b.box(oid, [x + 0.04, y + 0.04, z], [x + sx - 0.04, y + sy - 0.04, z + 0.12],
                          (0.6, 0.35, 0.25), PATTERN_PLASTER)
                    b.box(oid, [x, y, z + 0.12], [x + sx, y + sy, z + sz],
                          _jitter_color(rng, colors[item]), PATTERN_FABRIC)
                else:
                    b.box(oid, [x, y, z], [x + sx, y + sy, z + sz],
                          _jitter_color(rng, colors[item]), pat)
                break


def _against(b: _Builder, rng, pl: _Placer, room: str, cls: str, size, height, color,
             pattern, wall=None, items: tuple[str, ...] = (), offset: float = 0.0):
    spot = pl.against_wall(rng, size, wall=wall, offset=offset)
    if spot is None:
        return None
    lo, hi, w = spot
    oid = b.new_object(cls, f"{room}/{cls}")
    b.box(oid, [*lo, 0.0], [*hi, height], _jitter_color(rng, color), pattern)
    if items:
        _items_on(b, rng, room, lo, hi, height, items)
    return lo, hi, w


def _shelf(b: _Builder, rng, pl: _Placer, room: str) -> None:
    spot = pl.against_wall(rng, (0.9, 0.35))
    if spot is None:
        return
    lo, hi, wall = spot
    oid = b.new_object("shelf", f"{room}/shelf")
    color = _jitter_color(rng, _WOOD)
    ax, _ = _toward_center(lo, hi, wall)
    other = 1 - ax
    h = 1.8
    for side in (0, 1):
        s_lo, s_hi = np.array([*lo, 0.0]), np.array([*hi, h])
        if side == 0:
            s_hi[other] = lo[other] + 0.03
        else:
            s_lo[other] = hi[other] - 0.03
        b.box(oid, s_lo, s_hi, color, PATTERN_WOOD)
    levels = (0.05, 0.5, 0.95, 1.4, 1.77)
    for z in levels:
        b.box(oid, [*lo, z - 0.03], [*hi, z], color, PATTERN_WOOD)
    # Books on two shelves, one per shelf at most two.
    inner_lo, inner_hi = lo.copy(), hi.copy()
    inner_lo[other] += 0.05
    inner_hi[other] -= 0.05
    for z in rng.choice(np.array(levels[1:4]), size=2, replace=False):
        _items_on(b, rng, room, inner_lo, inner_hi, float(z), ("book",))


def _sofa(b: _Builder, rng, pl: _Placer, room: str) -> None:
    # The sofa stands 0.45 m off a wall; a bottle hides in the gap behind it.
    spot = pl.against_wall(rng, (2.0, 0.9), offset=0.0)
    if spot is None:
        return
    lo, hi, wall = spot
    ax, sgn = _toward_center(lo, hi, wall)
    s_lo, s_hi = lo.copy(), hi.copy()
    if sgn > 0:
        s_lo[ax] += 0.35
    else:
        s_hi[ax] -= 0.35
    oid = b.new_object("sofa", f"{room}/sofa")
    color = _jitter_color(rng, (0.3, 0.35, 0.55))
    b.box(oid, [*s_lo, 0.0], [*s_hi, 0.45], color, PATTERN_FABRIC)
    back_lo, back_hi = np.array([*s_lo, 0.45]), np.array([*s_hi, 0.95])
    if sgn > 0:
        back_hi[ax] = s_lo[ax] + 0.2
    else:
        back_lo[ax] = s_hi[ax] - 0.2
    b.box(oid, back_lo, back_hi, color, PATTERN_FABRIC)
    other = 1 - ax
    for side in (0, 1):
        a_lo, a_hi = np.array([*s_lo, 0.45]), np.array([*s_hi, 0.65])
        if side == 0:
            a_hi[other] = s_lo[other] + 0.18
        else:
            a_lo[other] = s_hi[other] - 0.18
        b.box(oid, a_lo, a_hi, color, PATTERN_FABRIC)
    cid = b.new_object("pillow", f"{room}/cushion")
    c_lo, c_hi = np.array([*s_lo, 0.45]), np.array([*s_hi, 0.75])
    c_lo[other] = s_lo[other] + 0.3
    c_hi[other] = c_lo[other] + 0.4
    if sgn > 0:
        c_lo[ax], c_hi[ax] = s_lo[ax] + 0.2, s_lo[ax] + 0.35
    else:
        c_lo[ax], c_hi[ax] = s_hi[ax] - 0.35, s_hi[ax] - 0.2
    b.box(cid, c_lo, c_hi, _jitter_color(rng, (0.85, 0.7, 0.2)), PATTERN_FABRIC)
    # Hidden behind the sofa back.
    hid = b.new_object("bottle", f"{room}/bottle_behind_sofa")
    g_lo, g_hi = lo.copy(), hi.copy()
    if sgn > 0:
        g_lo[ax], g_hi[ax] = lo[ax] + 0.1, lo[ax] + 0.2
    else:
        g_lo[ax], g_hi[ax] = hi[ax] - 0.2, hi[ax] - 0.1
    g_lo[other] = (lo[other] + hi[other]) / 2 - 0.05
    g_hi[other] = g_lo[other] + 0.1
    b.box(hid, [*g_lo, 0.0], [*g_hi, 0.3], (0.15, 0.45, 0.25), PATTERN_PLASTER)
    # A rug in front of it.
    r_lo, r_hi = s_lo.copy(), s_hi.copy()
    if sgn > 0:
        r_lo[ax], r_hi[ax] = s_hi[ax] + 0.1, s_hi[ax] + 1.5
    else:
        r_lo[ax], r_hi[ax] = s_lo[ax] - 1.5, s_lo[ax] - 0.1
    r_lo = np.maximum(r_lo, pl.lo)
    r_hi = np.minimum(r_hi, pl.hi)
    if np.all(r_hi - r_lo > 0.5):
        rid = b.new_object("rug", f"{room}/rug")
        b.box(rid, [*r_lo, 0.0], [*r_hi, 0.012], _jitter_color(rng, (0.6, 0.25, 0.2)),
              PATTERN_RUG, skip_bottom=True)


def _corner_plant(b: _Builder, rng, pl: _Placer, room: str) -> None:
    """A plant in a room corner (often hidden from the centre by nearby furniture)."""
    corners = [(0, 0), (1, 0), (0, 1), (1, 1)]
    for k in rng.permutation(4):
        cx, cy = corners[k]
        x = pl.lo[0] + 0.05 if cx == 0 else pl.hi[0] - 0.45
        y = pl.lo[1] + 0.05 if cy == 0 else pl.hi[1] - 0.45
        lo, hi = np.array([x, y]), np.array([x + 0.4, y + 0.4])
        if pl.free(lo, hi, gap=0.0):
            pl.take(lo, hi)
            oid = b.new_object("plant", f"{room}/plant")
            b.box(oid, [x + 0.08, y + 0.08, 0.0], [x + 0.32, y + 0.32, 0.35],
                  (0.55, 0.3, 0.2), PATTERN_PLASTER)
            b.box(oid, [x, y, 0.35], [x + 0.4, y + 0.4, 1.1],
                  _jitter_color(rng, (0.2, 0.5, 0.2)), PATTERN_FABRIC)
            return


def _floor_lamp(b: _Builder, rng, pl: _Placer, room: str) -> None:
    spot = pl.against_wall(rng, (0.35, 0.35), offset=0.1)
    if spot is None:
        return
    lo, hi, _ = spot
    oid = b.new_object("lamp", f"{room}/floor_lamp")
    c = (lo + hi) / 2
    b.box(oid, [c[0] - 0.15, c[1] - 0.15, 0.0], [c[0] + 0.15, c[1] + 0.15, 0.03], _METAL,
          PATTERN_FLAT)
    b.box(oid, [c[0] - 0.02, c[1] - 0.02, 0.03], [c[0] + 0.02, c[1] + 0.02, 1.45], _METAL,
          PATTERN_FLAT)
    b.box(oid, [c[0] - 0.17, c[1] - 0.17, 1.45], [c[0] + 0.17, c[1] + 0.17, 1.7],
          _jitter_color(rng, (0.95, 0.9, 0.75)), PATTERN_FABRIC)


def _wall_item(b: _Builder, rng, pl: _Placer, room: str, cls: str, size, z: float, color,
               pattern) -> None:
    """A thin object (picture, clock, towel) hung on a wall, away from doors and furniture."""
    lo, hi = pl.lo, pl.hi
    along, height = size
    for _ in range(40):
        w = ["s", "n", "w", "e"][int(rng.integers(4))]
        if w in ("s", "n"):
            if hi[0] - lo[0] < along + 0.4:
                continue
            x = rng.uniform(lo[0] + 0.2, hi[0] - 0.2 - along)
            y0 = lo[1] if w == "s" else hi[1] - 0.03
            p_lo, p_hi = np.array([x, y0, z]), np.array([x + along, y0 + 0.03, z + height])
        else:
            if hi[1] - lo[1] < along + 0.4:
                continue
            y = rng.uniform(lo[1] + 0.2, hi[1] - 0.2 - along)
            x0 = lo[0] if w == "w" else hi[0] - 0.03
            p_lo, p_hi = np.array([x0, y, z]), np.array([x0 + 0.03, y + along, z + height])
        if not pl.free(p_lo[:2], p_hi[:2], gap=0.1):
            continue
        oid = b.new_object(cls, f"{room}/{cls}")
        b.box(oid, p_lo, p_hi, _jitter_color(rng, color), pattern)
        return


def generate_apartment(seed: int = 0, config: ApartmentConfig | None = None) -> Scene:
    """Generate an apartment: five rooms and a hallway, furnished, deterministic by seed.

    Args:
        seed: random seed; the same seed and config give the same scene.
        config: size and proportions; defaults to ``ApartmentConfig()``.

    Returns:
        The scene, with rooms "living_room", "kitchen", "bedroom", "bathroom", "office"
        and "hallway".
    """
    cfg = config or ApartmentConfig()
    if int(seed) < 0:
        raise SimError(f"apartment seed must be >= 0; got {seed}")
    rng = np.random.default_rng(int(seed))
    W, D, t = cfg.width, cfg.depth, cfg.wall_thickness
    H = float(rng.uniform(cfg.ceiling_min, cfg.ceiling_max))
    hw = cfg.hallway_width
    y_h0 = float(rng.uniform(0.4, 0.5) * (D - hw))
    y_h1 = y_h0 + hw
    x_n = float(rng.uniform(0.52, 0.62) * W)  # living | kitchen
    x_s1 = float(rng.uniform(0.34, 0.4) * W)  # bedroom | bathroom
    x_s2 = x_s1 + float(rng.uniform(0.22, 0.26) * W)  # bathroom | office
    rects = {
        "living_room": ((0.0, y_h1), (x_n, D)),
        "kitchen": ((x_n, y_h1), (W, D)),
        "bedroom": ((0.0, 0.0), (x_s1, y_h0)),
        "bathroom": ((x_s1, 0.0), (x_s2, y_h0)),
        "office": ((x_s2, 0.0), (W, y_h0)),
        "hallway": ((0.0, y_h0), (W, y_h1)),
    }
    rooms = tuple(
        Room(name, np.array([[lo[0], lo[1], 0.0], [hi[0], hi[1], H]]))
        for name, (lo, hi) in rects.items()
    )

    def door_width() -> float:
        return float(rng.uniform(cfg.door_width_min, cfg.door_width_max))

    def door_in(a: float, b: float, width: float) -> tuple[float, float]:
        c = float(rng.uniform(a + 0.35 + width / 2, b - 0.35 - width / 2))
        return c, width

    # Doorways: (wall axis, fixed coordinate, centre along the wall, width).
    doors_y_h1 = [door_in(0.0, x_n, door_width()), door_in(x_n, W, door_width())]
    doors_y_h0 = [
        door_in(0.0, x_s1, door_width()),
        door_in(x_s1, x_s2, min(door_width(), x_s2 - x_s1 - 0.75)),
        door_in(x_s2, W, door_width()),
    ]
    doors_x_n = [door_in(y_h1, D, door_width())]  # living room <-> kitchen

    b = _Builder(rng)
    wall_color = _jitter_color(rng, (0.86, 0.84, 0.78), 0.05)
    wall_id = b.new_object("wall", "walls")

    def wall_x(y: float, x0: float, x1: float, doors, oid: int) -> None:
        """A wall along x at y from x0 to x1 with doorway gaps."""
        cuts = sorted(doors)
        x = x0
        for c, w in cuts:
            if c - w / 2 > x:
                b.box(oid, [x, y - t / 2, 0.0], [c - w / 2, y + t / 2, H], wall_color,
                      PATTERN_PLASTER)
            b.box(oid, [c - w / 2, y - t / 2, cfg.door_height], [c + w / 2, y + t / 2, H],
                  wall_color, PATTERN_PLASTER)
            x = c + w / 2
        if x1 > x:
            b.box(oid, [x, y - t / 2, 0.0], [x1, y + t / 2, H], wall_color, PATTERN_PLASTER)

    def wall_y(x: float, y0: float, y1: float, doors, oid: int) -> None:
        y = y0
        for c, w in sorted(doors):
            if c - w / 2 > y:
                b.box(oid, [x - t / 2, y, 0.0], [x + t / 2, c - w / 2, H], wall_color,
                      PATTERN_PLASTER)
            b.box(oid, [x - t / 2, c - w / 2, cfg.door_height], [x + t / 2, c + w / 2, H],
                  wall_color, PATTERN_PLASTER)
            y = c + w / 2
        if y1 > y:
            b.box(oid, [x - t / 2, y, 0.0], [x + t / 2, y1, H], wall_color, PATTERN_PLASTER)

    # Exterior walls (closed), then the interior ones.
    wall_x(0.0, -t / 2, W + t / 2, [], wall_id)
    wall_x(D, -t / 2, W + t / 2, [], wall_id)
    wall_y(0.0, t / 2, D - t / 2, [], wall_id)
    wall_y(W, t / 2, D - t / 2, [], wall_id)
    wall_x(y_h1, t / 2, W - t / 2, doors_y_h1, wall_id)
    wall_x(y_h0, t / 2, W - t / 2, doors_y_h0, wall_id)
    wall_y(x_n, y_h1 + t / 2, D - t / 2, doors_x_n, wall_id)
    wall_y(x_s1, t / 2, y_h0 - t / 2, [], wall_id)
    wall_y(x_s2, t / 2, y_h0 - t / 2, [], wall_id)

    floor_styles = {
        "living_room": ((0.6, 0.45, 0.3), PATTERN_WOOD),
        "kitchen": ((0.75, 0.75, 0.72), PATTERN_TILES),
        "bedroom": ((0.55, 0.4, 0.28), PATTERN_WOOD),
        "bathroom": ((0.65, 0.75, 0.8), PATTERN_TILES),
        "office": ((0.5, 0.42, 0.35), PATTERN_WOOD),
        "hallway": ((0.45, 0.35, 0.28), PATTERN_WOOD),
    }
    # Floors and ceilings end at the wall faces (no surface runs through a wall, so the
    # inside of a wall is a closed solid); door thresholds get their own floor pieces.
    for name, (lo, hi) in rects.items():
        fid = b.new_object("floor", f"{name}/floor")
        color, pat = floor_styles[name]
        color = _jitter_color(rng, color, 0.04)
        b.quad_up(fid, (lo[0] + t / 2, lo[1] + t / 2), (hi[0] - t / 2, hi[1] - t / 2), 0.0,
                  color, pat)
        if name == "hallway":
            for y, doors in ((y_h1, doors_y_h1), (y_h0, doors_y_h0)):
                for c, w in doors:
                    b.quad_up(fid, (c - w / 2, y - t / 2), (c + w / 2, y + t / 2), 0.0, color,
                              pat)
        if name == "living_room":
            for c, w in doors_x_n:
                b.quad_up(fid, (x_n - t / 2, c - w / 2), (x_n + t / 2, c + w / 2), 0.0, color,
                          pat)
    cid = b.new_object("ceiling", "ceiling")
    for lo, hi in rects.values():
        b.quad_up(cid, (lo[0] + t / 2, lo[1] + t / 2), (hi[0] - t / 2, hi[1] - t / 2), H,
                  (0.92, 0.92, 0.9), PATTERN_PLASTER, down=True)

    # Keep-out zones: 1.1 m in front of every doorway on both sides, inset room rects.
    keep: list[tuple[np.ndarray, np.ndarray]] = []
    for y, doors in ((y_h1, doors_y_h1), (y_h0, doors_y_h0)):
        for c, w in doors:
            keep.append((np.array([c - w / 2 - 0.2, y - 1.1]), np.array([c + w / 2 + 0.2,
                                                                         y + 1.1])))
    for c, w in doors_x_n:
        keep.append((np.array([x_n - 1.1, c - w / 2 - 0.2]), np.array([x_n + 1.1,
                                                                       c + w / 2 + 0.2])))

    def placer(name: str) -> _Placer:
        lo, hi = rects[name]
        inner = ((lo[0] + t / 2, lo[1] + t / 2), (hi[0] - t / 2, hi[1] - t / 2))
        return _Placer(inner, keep)

    # Living room.
    pl = placer("living_room")
    _sofa(b, rng, pl, "living_room")
    tv = _against(b, rng, pl, "living_room", "cabinet", (1.4, 0.45), 0.5, _DARK_WOOD,
                  PATTERN_WOOD)
    if tv is not None:
        lo, hi, w = tv
        ax, sgn = _toward_center(lo, hi, w)
        oid = b.new_object("tv", "living_room/tv")
        t_lo, t_hi = np.array([*lo, 0.55]), np.array([*hi, 1.2])
        other = 1 - ax
        t_lo[other] += 0.1
        t_hi[other] -= 0.1
        mid = (lo[ax] + hi[ax]) / 2
        t_lo[ax], t_hi[ax] = mid - 0.03, mid + 0.03
        b.box(oid, t_lo, t_hi, (0.05, 0.05, 0.06), PATTERN_FLAT)
        b.box(oid, [*((lo + hi) / 2 - 0.1), 0.5], [*((lo + hi) / 2 + 0.1), 0.55],
              (0.1, 0.1, 0.1), PATTERN_FLAT)
    _table(b, rng, pl, "living_room", "table", (0.9, 0.6), 0.45, 0, ("vase", "book"))
    _shelf(b, rng, pl, "living_room")
    _corner_plant(b, rng, pl, "living_room")
    _floor_lamp(b, rng, pl, "living_room")
    spot = pl.against_wall(rng, (0.85, 0.85), offset=0.05)
    if spot is not None:
        lo, hi, w = spot
        oid = b.new_object("armchair", "living_room/armchair")
        color = _jitter_color(rng, (0.55, 0.3, 0.25))
        b.box(oid, [*lo, 0.0], [*hi, 0.42], color, PATTERN_FABRIC)
        ax, sgn = _toward_center(lo, hi, w)
        a_lo, a_hi = np.array([*lo, 0.42]), np.array([*hi, 0.9])
        if sgn > 0:
            a_hi[ax] = lo[ax] + 0.2
        else:
            a_lo[ax] = hi[ax] - 0.2
        b.box(oid, a_lo, a_hi, color, PATTERN_FABRIC)
    _wall_item(b, rng, pl, "living_room", "picture", (0.8, 0.6), 1.3,
               (0.3, 0.5, 0.6), PATTERN_PLASTER)
    _wall_item(b, rng, pl, "living_room", "clock", (0.3, 0.3), 1.8,
               (0.9, 0.9, 0.85), PATTERN_FLAT)

    # Kitchen.
    pl = placer("kitchen")
    counter = _against(b, rng, pl, "kitchen", "counter", (1.8, 0.6), 0.9, (0.8, 0.8, 0.78),
                       PATTERN_TILES, items=("bowl", "bottle"))
    if counter is not None:
        lo, hi, w = counter
        oid = b.new_object("sink", "kitchen/sink")
        c = (lo + hi) / 2
        b.box(oid, [c[0] - 0.22, c[1] - 0.2, 0.9], [c[0] + 0.22, c[1] + 0.2, 0.95], _METAL,
              PATTERN_FLAT)
    _against(b, rng, pl, "kitchen", "fridge", (0.7, 0.7), 1.85, _WHITE, PATTERN_FLAT)
    _against(b, rng, pl, "kitchen", "oven", (0.6, 0.6), 0.9, (0.2, 0.2, 0.22), PATTERN_FLAT,
             items=("bowl",))
    _table(b, rng, pl, "kitchen", "table", (1.1, 0.8), 0.75, 2, ("vase", "bowl"))
    spot = pl.anywhere(rng, (0.35, 0.35), margin=0.3)
    if spot is not None:
        lo, hi = spot
        oid = b.new_object("stool", "kitchen/stool")
        b.box(oid, [*lo, 0.6], [*hi, 0.65], _jitter_color(rng, _WOOD), PATTERN_WOOD)
        c = (lo + hi) / 2
        b.box(oid, [c[0] - 0.03, c[1] - 0.03, 0.0], [c[0] + 0.03, c[1] + 0.03, 0.6], _METAL,
              PATTERN_FLAT)
    _wall_item(b, rng, pl, "kitchen", "clock", (0.3, 0.3), 1.9,
               (0.95, 0.95, 0.9), PATTERN_FLAT)

    # Bedroom.
    pl = placer("bedroom")
    _bed(b, rng, pl, "bedroom")
    _against(b, rng, pl, "bedroom", "wardrobe", (1.2, 0.6), 2.0, _WOOD, PATTERN_WOOD)
    _corner_plant(b, rng, pl, "bedroom")
    _wall_item(b, rng, pl, "bedroom", "picture", (0.6, 0.5), 1.4,
               (0.7, 0.4, 0.3), PATTERN_PLASTER)

    # Bathroom.
    pl = placer("bathroom")
    spot = pl.against_wall(rng, (1.6, 0.75))
    if spot is not None:
        lo, hi, _ = spot
        oid = b.new_object("bathtub", "bathroom/bathtub")
        b.box(oid, [*lo, 0.0], [*hi, 0.1], _WHITE, PATTERN_FLAT)
        for ax in (0, 1):
            for side in (0, 1):
                w_lo, w_hi = np.array([*lo, 0.1]), np.array([*hi, 0.55])
                if side == 0:
                    w_hi[ax] = lo[ax] + 0.07
                else:
                    w_lo[ax] = hi[ax] - 0.07
                b.box(oid, w_lo, w_hi, _WHITE, PATTERN_FLAT)
    spot = pl.against_wall(rng, (0.45, 0.7))
    if spot is not None:
        lo, hi, w = spot
        oid = b.new_object("toilet", "bathroom/toilet")
        ax, sgn = _toward_center(lo, hi, w)
        b.box(oid, [*lo, 0.0], [*hi, 0.42], _WHITE, PATTERN_FLAT)
        k_lo, k_hi = np.array([*lo, 0.42]), np.array([*hi, 0.8])
        if sgn > 0:
            k_hi[ax] = lo[ax] + 0.2
        else:
            k_lo[ax] = hi[ax] - 0.2
        b.box(oid, k_lo, k_hi, _WHITE, PATTERN_FLAT)
    sink = _against(b, rng, pl, "bathroom", "cabinet", (0.6, 0.45), 0.8, _WHITE, PATTERN_WOOD)
    if sink is not None:
        lo, hi, _ = sink
        oid = b.new_object("sink", "bathroom/sink")
        b.box(oid, [*(lo + 0.05), 0.8], [*(hi - 0.05), 0.88], _WHITE, PATTERN_FLAT)
    _wall_item(b, rng, pl, "bathroom", "towel", (0.5, 0.6), 1.0,
               (0.3, 0.6, 0.8), PATTERN_FABRIC)

    # Office.
    pl = placer("office")
    spot = pl.against_wall(rng, (1.3, 0.7))
    if spot is not None:
        lo, hi, w = spot
        oid = b.new_object("desk", "office/desk")
        color = _jitter_color(rng, _WOOD)
        b.box(oid, [*lo, 0.72], [*hi, 0.76], color, PATTERN_WOOD)
        other = 1 - _toward_center(lo, hi, w)[0]
        for side in (0, 1):
            d_lo, d_hi = np.array([*lo, 0.0]), np.array([*hi, 0.72])
            if side == 0:
                d_hi[other] = lo[other] + 0.45  # drawer block
            else:
                d_lo[other] = hi[other] - 0.05  # leg panel
            b.box(oid, d_lo, d_hi, color, PATTERN_WOOD)
        _items_on(b, rng, "office", lo, hi, 0.76, ("monitor", "bottle"))
        ax, sgn = _toward_center(lo, hi, w)
        c = (lo + hi) / 2
        c_lo, c_hi = c - 0.22, c + 0.22
        if sgn > 0:
            c_lo[ax], c_hi[ax] = hi[ax] - 0.15, hi[ax] + 0.29
        else:
            c_lo[ax], c_hi[ax] = lo[ax] - 0.29, lo[ax] + 0.15
        _chair(b, rng, "office", c_lo, c_hi, ax, -sgn)
        pl.take(c_lo, c_hi)
    _shelf(b, rng, pl, "office")
    cab = _against(b, rng, pl, "office", "cabinet", (0.8, 0.45), 1.0, (0.4, 0.4, 0.45),
                   PATTERN_FLAT, items=("plant",))
    if cab is not None:
        # A basket hidden in the gap beside the cabinet, against the wall.
        lo, hi, w = cab
        ax, _ = _toward_center(lo, hi, w)
        other = 1 - ax
        k_lo, k_hi = lo.copy(), hi.copy()
        k_lo[other], k_hi[other] = hi[other] + 0.02, hi[other] + 0.3
        k_hi[ax] = k_lo[ax] + 0.3
        if pl.free(k_lo, k_hi, gap=0.0):
            pl.take(k_lo, k_hi)
            oid = b.new_object("basket", "office/basket")
            b.box(oid, [*k_lo, 0.0], [*k_hi, 0.25], (0.7, 0.55, 0.3), PATTERN_FABRIC)
    _wall_item(b, rng, pl, "office", "picture", (0.7, 0.5), 1.4,
               (0.4, 0.6, 0.3), PATTERN_PLASTER)

    # Hallway: a low cabinet with a vase and a plant, pictures.
    pl = placer("hallway")
    _against(b, rng, pl, "hallway", "cabinet", (0.9, 0.35), 0.8, _DARK_WOOD, PATTERN_WOOD,
             items=("vase",))
    _corner_plant(b, rng, pl, "hallway")
    _wall_item(b, rng, pl, "hallway", "picture", (0.6, 0.5), 1.35,
               (0.6, 0.3, 0.5), PATTERN_PLASTER)
    return b.build(rooms, name=f"apartment_{int(seed)}")
