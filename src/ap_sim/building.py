"""Building blocks of generated scenes: the box mesh builder, furniture and furnished rooms.

Every generated scene (the apartment and the other families in ``ap_sim.families``) is built
from axis-aligned boxes: ``MeshBuilder`` accumulates them into one mesh with a per-face object
id, base colour and procedural pattern; ``Placer`` samples free footprints inside one room
(away from the keep-out zones in front of doorways); the ``place_*`` functions add one piece of
furniture (often with small objects on it) and the ``furnish_*`` functions a whole room of a
kind. All draw from the scene's random generator in a fixed order, so a seed gives one scene.
"""

from __future__ import annotations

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
"""Class names of generated scenes (every family); index = class id."""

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

class MeshBuilder:
    """Accumulates boxes into one mesh with per-face object, colour and pattern.

    Args:
        rng: the scene's random generator (kept for the furniture helpers' convenience).
    """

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
        """Register an object; a repeated name gets a ``_<k>`` suffix.

        Args:
            class_name: one of ``CLASS_NAMES``.
            name: its name, e.g. "kitchen/bowl".

        Returns:
            The new object id (1, 2, ...).
        """
        oid = len(self.objects) + 1
        base, k = name, 0
        while name in self.names:
            k += 1
            name = f"{base}_{k}"
        self.names.add(name)
        self.objects.append((oid, _CID[class_name], name))
        return oid

    def box(self, oid: int, lo, hi, color, pattern: int, skip_bottom: bool = False) -> None:
        """An axis-aligned box of object ``oid`` with outward faces.

        Args:
            oid: object id.
            lo: (3,) min corner, metres.
            hi: (3,) max corner, metres.
            color: (3,) base colour in [0, 1].
            pattern: ``PATTERN_*`` kind.
            skip_bottom: leave out the bottom face (rugs lying on the floor).
        """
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
        """The scene of everything added so far.

        Args:
            rooms: the scene's rooms.
            name: the scene's name.

        Returns:
            The scene, with class names ``CLASS_NAMES``.
        """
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


def jitter_color(rng: np.random.Generator, rgb, amount: float = 0.08) -> np.ndarray:
    """``rgb`` with each channel moved by up to ``amount``, clipped to [0.03, 0.97]."""
    c = np.asarray(rgb, np.float64) + rng.uniform(-amount, amount, 3)
    return np.clip(c, 0.03, 0.97)


class Placer:
    """Rejection sampling of rectangular footprints inside one room.

    Args:
        rect: ((x0, y0), (x1, y1)) the room's floor inside its walls, metres.
        keepout: footprints already taken (clearances in front of doorways, ...).
    """

    def __init__(self, rect, keepout: list[tuple[np.ndarray, np.ndarray]]) -> None:
        self.lo = np.asarray(rect[0], np.float64)
        self.hi = np.asarray(rect[1], np.float64)
        self.taken: list[tuple[np.ndarray, np.ndarray]] = list(keepout)

    def free(self, lo, hi, gap: float = 0.05) -> bool:
        """Whether footprint lo..hi lies in the room and ``gap`` away from all taken ones."""
        if np.any(lo < self.lo - 1e-9) or np.any(hi > self.hi + 1e-9):
            return False
        return all(
            not (np.all(lo < t_hi + gap) and np.all(hi > t_lo - gap)) for t_lo, t_hi in self.taken
        )

    def take(self, lo, hi) -> None:
        """Mark footprint lo..hi as taken."""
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
        """Footprint of ``size`` (x, y) at least ``margin`` from the walls; returns lo, hi."""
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


WOOD = (0.55, 0.38, 0.22)
DARK_WOOD = (0.35, 0.23, 0.14)
WHITE = (0.9, 0.9, 0.88)
METAL = (0.7, 0.72, 0.75)


def toward_center(lo, hi, wall: str) -> tuple[int, float]:
    """Axis and sign pointing from a wall-placed footprint into the room."""
    return {"s": (1, 1.0), "n": (1, -1.0), "w": (0, 1.0), "e": (0, -1.0)}[wall]


def place_bed(b: MeshBuilder, rng, pl: Placer, room: str, size=(1.6, 2.1)) -> bool:
    """A bed with headboard and two pillows; a nightstand with a lamp beside it.

    Returns:
        Whether there was room for it.
    """
    spot = pl.against_wall(rng, size, gap=0.05)
    if spot is None:
        return False
    lo, hi, wall = spot
    oid = b.new_object("bed", f"{room}/bed")
    b.box(oid, [*lo, 0.0], [*hi, 0.3], jitter_color(rng, WOOD), PATTERN_WOOD)
    b.box(oid, [lo[0] + 0.03, lo[1] + 0.03, 0.3], [hi[0] - 0.03, hi[1] - 0.03, 0.52],
          jitter_color(rng, (0.8, 0.8, 0.85)), PATTERN_FABRIC)
    ax, sgn = toward_center(lo, hi, wall)
    hb_lo, hb_hi = np.array([*lo, 0.0]), np.array([*hi, 1.05])
    if sgn > 0:
        hb_hi[ax] = lo[ax] + 0.06
    else:
        hb_lo[ax] = hi[ax] - 0.06
    b.box(oid, hb_lo, hb_hi, jitter_color(rng, DARK_WOOD), PATTERN_WOOD)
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
        b.box(pid, p_lo, p_hi, jitter_color(rng, (0.9, 0.85, 0.7)), PATTERN_FABRIC)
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
        b.box(nid, [*n_lo, 0.0], [*n_hi, 0.55], jitter_color(rng, WOOD), PATTERN_WOOD)
        lid = b.new_object("lamp", f"{room}/table_lamp")
        c = (n_lo + n_hi) / 2
        b.box(lid, [c[0] - 0.03, c[1] - 0.03, 0.55], [c[0] + 0.03, c[1] + 0.03, 0.8],
              METAL, PATTERN_FLAT)
        b.box(lid, [c[0] - 0.12, c[1] - 0.12, 0.8], [c[0] + 0.12, c[1] + 0.12, 0.98],
              jitter_color(rng, (0.95, 0.9, 0.7)), PATTERN_FABRIC)
    return True


def place_table(b: MeshBuilder, rng, pl: Placer, room: str, cls: str, size, height,
                chairs: int, items: tuple[str, ...]) -> bool:
    """A table of class ``cls`` away from the walls, up to four chairs, ``items`` on top.

    Returns:
        Whether there was room for it.
    """
    spot = pl.anywhere(rng, size, margin=0.6)
    if spot is None:
        return False
    lo, hi = spot
    oid = b.new_object(cls, f"{room}/{cls}")
    color = jitter_color(rng, WOOD)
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
        place_chair(b, rng, room, c_lo, c_hi, ax, sgn)
        placed += 1
    place_items_on(b, rng, room, lo, hi, height, items)
    return True


def place_chair(b: MeshBuilder, rng, room: str, lo, hi, ax: int, sgn: float) -> None:
    """A chair on footprint lo..hi, its back on the ``sgn`` side of axis ``ax``."""
    oid = b.new_object("chair", f"{room}/chair")
    color = jitter_color(rng, DARK_WOOD)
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


def place_items_on(b: MeshBuilder, rng, room: str, lo, hi, z: float,
                   items: tuple[str, ...]) -> None:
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
                          jitter_color(rng, colors[item]), PATTERN_FABRIC)
                else:
                    b.box(oid, [x, y, z], [x + sx, y + sy, z + sz],
                          jitter_color(rng, colors[item]), pat)
                break


def place_against(b: MeshBuilder, rng, pl: Placer, room: str, cls: str, size, height, color,
                  pattern, wall=None, items: tuple[str, ...] = (), offset: float = 0.0):
    """A block of class ``cls`` against a wall with ``items`` on top; returns lo, hi, wall."""
    spot = pl.against_wall(rng, size, wall=wall, offset=offset)
    if spot is None:
        return None
    lo, hi, w = spot
    oid = b.new_object(cls, f"{room}/{cls}")
    b.box(oid, [*lo, 0.0], [*hi, height], jitter_color(rng, color), pattern)
    if items:
        place_items_on(b, rng, room, lo, hi, height, items)
    return lo, hi, w


def place_shelf(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A 1.8 m open shelf against a wall with books on two of its boards."""
    spot = pl.against_wall(rng, (0.9, 0.35))
    if spot is None:
        return
    lo, hi, wall = spot
    oid = b.new_object("shelf", f"{room}/shelf")
    color = jitter_color(rng, WOOD)
    ax, _ = toward_center(lo, hi, wall)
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
        place_items_on(b, rng, room, inner_lo, inner_hi, float(z), ("book",))


def place_sofa(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A sofa with a cushion, a bottle hidden behind it and a rug in front."""
    # The sofa stands 0.45 m off a wall; a bottle hides in the gap behind it.
    spot = pl.against_wall(rng, (2.0, 0.9), offset=0.0)
    if spot is None:
        return
    lo, hi, wall = spot
    ax, sgn = toward_center(lo, hi, wall)
    s_lo, s_hi = lo.copy(), hi.copy()
    if sgn > 0:
        s_lo[ax] += 0.35
    else:
        s_hi[ax] -= 0.35
    oid = b.new_object("sofa", f"{room}/sofa")
    color = jitter_color(rng, (0.3, 0.35, 0.55))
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
    b.box(cid, c_lo, c_hi, jitter_color(rng, (0.85, 0.7, 0.2)), PATTERN_FABRIC)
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
        b.box(rid, [*r_lo, 0.0], [*r_hi, 0.012], jitter_color(rng, (0.6, 0.25, 0.2)),
              PATTERN_RUG, skip_bottom=True)


def place_corner_plant(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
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
                  jitter_color(rng, (0.2, 0.5, 0.2)), PATTERN_FABRIC)
            return


def place_floor_lamp(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A 1.7 m floor lamp near a wall."""
    spot = pl.against_wall(rng, (0.35, 0.35), offset=0.1)
    if spot is None:
        return
    lo, hi, _ = spot
    oid = b.new_object("lamp", f"{room}/floor_lamp")
    c = (lo + hi) / 2
    b.box(oid, [c[0] - 0.15, c[1] - 0.15, 0.0], [c[0] + 0.15, c[1] + 0.15, 0.03], METAL,
          PATTERN_FLAT)
    b.box(oid, [c[0] - 0.02, c[1] - 0.02, 0.03], [c[0] + 0.02, c[1] + 0.02, 1.45], METAL,
          PATTERN_FLAT)
    b.box(oid, [c[0] - 0.17, c[1] - 0.17, 1.45], [c[0] + 0.17, c[1] + 0.17, 1.7],
          jitter_color(rng, (0.95, 0.9, 0.75)), PATTERN_FABRIC)


def place_wall_item(b: MeshBuilder, rng, pl: Placer, room: str, cls: str, size, z: float,
                    color, pattern) -> None:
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
        b.box(oid, p_lo, p_hi, jitter_color(rng, color), pattern)
        return



# Composite pieces of the furnished rooms.


def place_tv_cabinet(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A low cabinet against a wall with a flat TV on a stand."""
    tv = place_against(b, rng, pl, room, "cabinet", (1.4, 0.45), 0.5, DARK_WOOD, PATTERN_WOOD)
    if tv is None:
        return
    lo, hi, w = tv
    ax, sgn = toward_center(lo, hi, w)
    oid = b.new_object("tv", f"{room}/tv")
    t_lo, t_hi = np.array([*lo, 0.55]), np.array([*hi, 1.2])
    other = 1 - ax
    t_lo[other] += 0.1
    t_hi[other] -= 0.1
    mid = (lo[ax] + hi[ax]) / 2
    t_lo[ax], t_hi[ax] = mid - 0.03, mid + 0.03
    b.box(oid, t_lo, t_hi, (0.05, 0.05, 0.06), PATTERN_FLAT)
    b.box(oid, [*((lo + hi) / 2 - 0.1), 0.5], [*((lo + hi) / 2 + 0.1), 0.55],
          (0.1, 0.1, 0.1), PATTERN_FLAT)


def place_armchair(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """An armchair against a wall, its back to the wall."""
    spot = pl.against_wall(rng, (0.85, 0.85), offset=0.05)
    if spot is None:
        return
    lo, hi, w = spot
    oid = b.new_object("armchair", f"{room}/armchair")
    color = jitter_color(rng, (0.55, 0.3, 0.25))
    b.box(oid, [*lo, 0.0], [*hi, 0.42], color, PATTERN_FABRIC)
    ax, sgn = toward_center(lo, hi, w)
    a_lo, a_hi = np.array([*lo, 0.42]), np.array([*hi, 0.9])
    if sgn > 0:
        a_hi[ax] = lo[ax] + 0.2
    else:
        a_lo[ax] = hi[ax] - 0.2
    b.box(oid, a_lo, a_hi, color, PATTERN_FABRIC)


def place_kitchen_counter(b: MeshBuilder, rng, pl: Placer, room: str,
                          size=(1.8, 0.6)) -> None:
    """A tiled counter against a wall with a bowl, a bottle and a sink."""
    counter = place_against(b, rng, pl, room, "counter", size, 0.9, (0.8, 0.8, 0.78),
                            PATTERN_TILES, items=("bowl", "bottle"))
    if counter is None:
        return
    lo, hi, _ = counter
    oid = b.new_object("sink", f"{room}/sink")
    c = (lo + hi) / 2
    b.box(oid, [c[0] - 0.22, c[1] - 0.2, 0.9], [c[0] + 0.22, c[1] + 0.2, 0.95], METAL,
          PATTERN_FLAT)


def place_stool(b: MeshBuilder, rng, room: str, lo, hi) -> None:
    """A bar stool on footprint lo..hi (seat at 0.65 m on a post)."""
    oid = b.new_object("stool", f"{room}/stool")
    b.box(oid, [*lo, 0.6], [*hi, 0.65], jitter_color(rng, WOOD), PATTERN_WOOD)
    c = (lo + hi) / 2
    b.box(oid, [c[0] - 0.03, c[1] - 0.03, 0.0], [c[0] + 0.03, c[1] + 0.03, 0.6], METAL,
          PATTERN_FLAT)


def place_bathtub(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A bathtub against a wall (a floor slab and four low walls)."""
    spot = pl.against_wall(rng, (1.6, 0.75))
    if spot is None:
        return
    lo, hi, _ = spot
    oid = b.new_object("bathtub", f"{room}/bathtub")
    b.box(oid, [*lo, 0.0], [*hi, 0.1], WHITE, PATTERN_FLAT)
    for ax in (0, 1):
        for side in (0, 1):
            w_lo, w_hi = np.array([*lo, 0.1]), np.array([*hi, 0.55])
            if side == 0:
                w_hi[ax] = lo[ax] + 0.07
            else:
                w_lo[ax] = hi[ax] - 0.07
            b.box(oid, w_lo, w_hi, WHITE, PATTERN_FLAT)


def place_toilet(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A toilet against a wall, its tank at the wall."""
    spot = pl.against_wall(rng, (0.45, 0.7))
    if spot is None:
        return
    lo, hi, w = spot
    oid = b.new_object("toilet", f"{room}/toilet")
    ax, sgn = toward_center(lo, hi, w)
    b.box(oid, [*lo, 0.0], [*hi, 0.42], WHITE, PATTERN_FLAT)
    k_lo, k_hi = np.array([*lo, 0.42]), np.array([*hi, 0.8])
    if sgn > 0:
        k_hi[ax] = lo[ax] + 0.2
    else:
        k_lo[ax] = hi[ax] - 0.2
    b.box(oid, k_lo, k_hi, WHITE, PATTERN_FLAT)


def place_wash_basin(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A vanity cabinet against a wall with a sink on top."""
    sink = place_against(b, rng, pl, room, "cabinet", (0.6, 0.45), 0.8, WHITE, PATTERN_WOOD)
    if sink is None:
        return
    lo, hi, _ = sink
    oid = b.new_object("sink", f"{room}/sink")
    b.box(oid, [*(lo + 0.05), 0.8], [*(hi - 0.05), 0.88], WHITE, PATTERN_FLAT)


def place_desk(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A desk against a wall (drawer block, leg panel) with a monitor, a bottle and a chair."""
    spot = pl.against_wall(rng, (1.3, 0.7))
    if spot is None:
        return
    lo, hi, w = spot
    oid = b.new_object("desk", f"{room}/desk")
    color = jitter_color(rng, WOOD)
    b.box(oid, [*lo, 0.72], [*hi, 0.76], color, PATTERN_WOOD)
    other = 1 - toward_center(lo, hi, w)[0]
    for side in (0, 1):
        d_lo, d_hi = np.array([*lo, 0.0]), np.array([*hi, 0.72])
        if side == 0:
            d_hi[other] = lo[other] + 0.45  # drawer block
        else:
            d_lo[other] = hi[other] - 0.05  # leg panel
        b.box(oid, d_lo, d_hi, color, PATTERN_WOOD)
    place_items_on(b, rng, room, lo, hi, 0.76, ("monitor", "bottle"))
    ax, sgn = toward_center(lo, hi, w)
    c = (lo + hi) / 2
    c_lo, c_hi = c - 0.22, c + 0.22
    if sgn > 0:
        c_lo[ax], c_hi[ax] = hi[ax] - 0.15, hi[ax] + 0.29
    else:
        c_lo[ax], c_hi[ax] = lo[ax] - 0.29, lo[ax] + 0.15
    place_chair(b, rng, room, c_lo, c_hi, ax, -sgn)
    pl.take(c_lo, c_hi)


def place_filing_cabinet(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A metal cabinet with a plant on top and a basket hidden in the gap beside it."""
    cab = place_against(b, rng, pl, room, "cabinet", (0.8, 0.45), 1.0, (0.4, 0.4, 0.45),
                        PATTERN_FLAT, items=("plant",))
    if cab is None:
        return
    lo, hi, w = cab
    ax, _ = toward_center(lo, hi, w)
    other = 1 - ax
    k_lo, k_hi = lo.copy(), hi.copy()
    k_lo[other], k_hi[other] = hi[other] + 0.02, hi[other] + 0.3
    k_hi[ax] = k_lo[ax] + 0.3
    if pl.free(k_lo, k_hi, gap=0.0):
        pl.take(k_lo, k_hi)
        oid = b.new_object("basket", f"{room}/basket")
        b.box(oid, [*k_lo, 0.0], [*k_hi, 0.25], (0.7, 0.55, 0.3), PATTERN_FABRIC)


def place_picture(b: MeshBuilder, rng, pl: Placer, room: str, size=(0.7, 0.5), z: float = 1.4,
                  color=(0.4, 0.6, 0.3)) -> None:
    """A picture on a wall."""
    place_wall_item(b, rng, pl, room, "picture", size, z, color, PATTERN_PLASTER)


def place_clock(b: MeshBuilder, rng, pl: Placer, room: str, z: float = 1.8,
                color=(0.9, 0.9, 0.85)) -> None:
    """A wall clock."""
    place_wall_item(b, rng, pl, room, "clock", (0.3, 0.3), z, color, PATTERN_FLAT)


# Furnished rooms: one function per kind of room, used by every family.


def furnish_living_room(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Sofa with rug, TV on a cabinet, coffee table, shelf, plant, lamp, armchair, wall items."""
    place_sofa(b, rng, pl, room)
    place_tv_cabinet(b, rng, pl, room)
    place_table(b, rng, pl, room, "table", (0.9, 0.6), 0.45, 0, ("vase", "book"))
    place_shelf(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_floor_lamp(b, rng, pl, room)
    place_armchair(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.8, 0.6), 1.3, (0.3, 0.5, 0.6))
    place_clock(b, rng, pl, room, 1.8, (0.9, 0.9, 0.85))


def furnish_kitchen(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Counter with sink, fridge, oven, table with two chairs, a stool, a clock."""
    place_kitchen_counter(b, rng, pl, room)
    place_against(b, rng, pl, room, "fridge", (0.7, 0.7), 1.85, WHITE, PATTERN_FLAT)
    place_against(b, rng, pl, room, "oven", (0.6, 0.6), 0.9, (0.2, 0.2, 0.22), PATTERN_FLAT,
                  items=("bowl",))
    place_table(b, rng, pl, room, "table", (1.1, 0.8), 0.75, 2, ("vase", "bowl"))
    spot = pl.anywhere(rng, (0.35, 0.35), margin=0.3)
    if spot is not None:
        place_stool(b, rng, room, *spot)
    place_clock(b, rng, pl, room, 1.9, (0.95, 0.95, 0.9))


def furnish_bedroom(b: MeshBuilder, rng, pl: Placer, room: str,
                    bed_sizes=((1.6, 2.1),)) -> None:
    """Bed with nightstand and lamp, wardrobe, plant, picture.

    The bed is the first of ``bed_sizes`` (width, length) that fits.
    """
    for size in bed_sizes:
        if place_bed(b, rng, pl, room, size):
            break
    place_against(b, rng, pl, room, "wardrobe", (1.2, 0.6), 2.0, WOOD, PATTERN_WOOD)
    place_corner_plant(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.6, 0.5), 1.4, (0.7, 0.4, 0.3))


def furnish_bathroom(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Bathtub, toilet, wash basin, towel."""
    place_bathtub(b, rng, pl, room)
    place_toilet(b, rng, pl, room)
    place_wash_basin(b, rng, pl, room)
    place_wall_item(b, rng, pl, room, "towel", (0.5, 0.6), 1.0, (0.3, 0.6, 0.8), PATTERN_FABRIC)


def furnish_study(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Desk with monitor and chair, shelf, filing cabinet with plant and basket, picture."""
    place_desk(b, rng, pl, room)
    place_shelf(b, rng, pl, room)
    place_filing_cabinet(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.7, 0.5), 1.4, (0.4, 0.6, 0.3))


def furnish_hallway(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A low cabinet with a vase, a plant, a picture."""
    place_against(b, rng, pl, room, "cabinet", (0.9, 0.35), 0.8, DARK_WOOD, PATTERN_WOOD,
                  items=("vase",))
    place_corner_plant(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.6, 0.5), 1.35, (0.6, 0.3, 0.5))


def place_island(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A kitchen island away from the walls with a bowl and a bottle, stools on one side."""
    spot = pl.anywhere(rng, (1.6, 0.8) if rng.uniform() < 0.5 else (0.8, 1.6), margin=0.9)
    if spot is None:
        return
    lo, hi = spot
    oid = b.new_object("counter", f"{room}/island")
    b.box(oid, [*lo, 0.0], [*hi, 0.9], jitter_color(rng, (0.8, 0.8, 0.78)), PATTERN_TILES)
    place_items_on(b, rng, room, lo, hi, 0.9, ("bowl", "bottle"))
    long_ax = 0 if hi[0] - lo[0] > hi[1] - lo[1] else 1
    ax = 1 - long_ax
    side = int(rng.integers(2))
    for f in (1 / 3, 2 / 3):
        c = lo + (hi - lo) * 0.5
        c[long_ax] = lo[long_ax] + f * (hi[long_ax] - lo[long_ax])
        s_lo, s_hi = c - 0.175, c + 0.175
        if side == 0:
            s_hi[ax] = lo[ax] - 0.12
            s_lo[ax] = s_hi[ax] - 0.35
        else:
            s_lo[ax] = hi[ax] + 0.12
            s_hi[ax] = s_lo[ax] + 0.35
        if pl.free(s_lo, s_hi, gap=0.0):
            pl.take(s_lo, s_hi)
            place_stool(b, rng, room, s_lo, s_hi)


def place_floor_basket(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A laundry or storage basket on the floor against a wall."""
    spot = pl.against_wall(rng, (0.45, 0.35))
    if spot is None:
        return
    lo, hi, _ = spot
    oid = b.new_object("basket", f"{room}/basket")
    b.box(oid, [*lo, 0.0], [*hi, 0.35], jitter_color(rng, (0.7, 0.55, 0.3)), PATTERN_FABRIC)


def furnish_office_room(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A small office: desk with monitor and chair, filing cabinet, shelf, plant, wall items."""
    place_desk(b, rng, pl, room)
    place_filing_cabinet(b, rng, pl, room)
    if rng.uniform() < 0.5:
        place_shelf(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.7, 0.5), 1.4, (0.35, 0.45, 0.65))
    if rng.uniform() < 0.5:
        place_clock(b, rng, pl, room, 1.85)


def furnish_workspace(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """An open office: three desks with monitors and chairs, shelf, cabinets, plants."""
    for _ in range(3):
        place_desk(b, rng, pl, room)
    place_shelf(b, rng, pl, room)
    place_filing_cabinet(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_floor_lamp(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.9, 0.6), 1.35, (0.6, 0.5, 0.3))
    place_clock(b, rng, pl, room, 1.9)


def furnish_meeting_room(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """A long table with four chairs, a TV on a cabinet, a plant, a picture and a clock."""
    for size in ((2.0, 1.0), (1.0, 2.0), (1.4, 0.9), (0.9, 1.4)):  # the largest that fits
        if place_table(b, rng, pl, room, "table", size, 0.75, 4, ("bottle", "bowl", "book")):
            break
    place_tv_cabinet(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_picture(b, rng, pl, room, (1.0, 0.6), 1.3, (0.5, 0.3, 0.5))
    place_clock(b, rng, pl, room, 1.9)


def furnish_lounge(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Sofa with rug, armchair, coffee table, floor lamp, plant, shelf, picture."""
    place_sofa(b, rng, pl, room)
    place_armchair(b, rng, pl, room)
    place_table(b, rng, pl, room, "table", (0.8, 0.6), 0.45, 0, ("vase", "book"))
    place_floor_lamp(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_shelf(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.8, 0.6), 1.3, (0.2, 0.5, 0.5))


def furnish_dining_room(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Dining table with four chairs, a sideboard with a vase and a bowl, plant, wall items."""
    for size in ((1.6, 0.9), (0.9, 1.6), (1.2, 0.8), (0.8, 1.2)):  # the largest that fits
        if place_table(b, rng, pl, room, "table", size, 0.75, 4, ("vase", "bowl", "bottle")):
            break
    place_against(b, rng, pl, room, "cabinet", (1.4, 0.45), 0.85, DARK_WOOD, PATTERN_WOOD,
                  items=("vase", "bowl"))
    place_corner_plant(b, rng, pl, room)
    place_floor_lamp(b, rng, pl, room)
    place_picture(b, rng, pl, room, (0.9, 0.6), 1.35, (0.65, 0.45, 0.25))
    place_clock(b, rng, pl, room, 1.9, (0.85, 0.8, 0.7))


def furnish_library(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Three shelves with books, an armchair with a floor lamp, a side table, a plant."""
    for _ in range(3):
        place_shelf(b, rng, pl, room)
    place_armchair(b, rng, pl, room)
    place_floor_lamp(b, rng, pl, room)
    place_table(b, rng, pl, room, "table", (0.6, 0.6), 0.5, 0, ("book", "vase"))
    place_corner_plant(b, rng, pl, room)
    place_clock(b, rng, pl, room, 1.9)


def furnish_storage(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Two shelves, a wardrobe, a cabinet with baskets, baskets on the floor."""
    place_shelf(b, rng, pl, room)
    place_shelf(b, rng, pl, room)
    place_against(b, rng, pl, room, "wardrobe", (1.0, 0.6), 2.0, (0.6, 0.6, 0.62),
                  PATTERN_FLAT)
    place_against(b, rng, pl, room, "cabinet", (1.0, 0.5), 0.9, (0.5, 0.45, 0.4), PATTERN_WOOD,
                  items=("basket", "bottle"))
    place_floor_basket(b, rng, pl, room)
    place_floor_basket(b, rng, pl, room)


def furnish_gallery(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Pictures on every wall, plants in corners, a plinth with a vase, a stool."""
    for k in range(4):
        place_picture(b, rng, pl, room, (0.9 - 0.1 * k, 0.6), 1.3 + 0.05 * k,
                      ((0.2, 0.3, 0.6), (0.7, 0.3, 0.2), (0.3, 0.6, 0.3), (0.6, 0.5, 0.2))[k])
    place_corner_plant(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_against(b, rng, pl, room, "cabinet", (0.5, 0.5), 1.0, WHITE, PATTERN_FLAT,
                  items=("vase",))
    spot = pl.anywhere(rng, (0.35, 0.35), margin=0.8)
    if spot is not None:
        place_stool(b, rng, room, *spot)


def furnish_corridor(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """Plants at the ends, a low cabinet with a vase, pictures, a clock."""
    place_corner_plant(b, rng, pl, room)
    place_corner_plant(b, rng, pl, room)
    place_against(b, rng, pl, room, "cabinet", (0.9, 0.35), 0.8, DARK_WOOD, PATTERN_WOOD,
                  items=("vase",))
    for k in range(3):
        place_picture(b, rng, pl, room, (0.6, 0.5), 1.35,
                      ((0.6, 0.3, 0.5), (0.3, 0.4, 0.6), (0.5, 0.6, 0.3))[k])
    place_clock(b, rng, pl, room, 1.9)


def furnish_kitchen_area(b: MeshBuilder, rng, pl: Placer, room: str) -> None:
    """An open kitchen: counter with sink, fridge, oven, island with stools, clock."""
    place_kitchen_counter(b, rng, pl, room, (2.2, 0.6))
    place_against(b, rng, pl, room, "fridge", (0.7, 0.7), 1.85, WHITE, PATTERN_FLAT)
    place_against(b, rng, pl, room, "oven", (0.6, 0.6), 0.9, (0.2, 0.2, 0.22), PATTERN_FLAT,
                  items=("bowl",))
    place_island(b, rng, pl, room)
    place_clock(b, rng, pl, room, 1.9, (0.95, 0.95, 0.9))


def furnish_bedroom_suite(b: MeshBuilder, rng, pl: Placer, room: str,
                          bed_sizes=((1.6, 2.1),)) -> None:
    """A bedroom with an armchair, a basket and a clock besides the usual."""
    furnish_bedroom(b, rng, pl, room, bed_sizes)
    place_armchair(b, rng, pl, room)
    place_floor_basket(b, rng, pl, room)
    place_clock(b, rng, pl, room, 1.9)


__all__ = [
    "CLASS_NAMES",
    "DARK_WOOD",
    "METAL",
    "WHITE",
    "WOOD",
    "MeshBuilder",
    "Placer",
    "furnish_bathroom",
    "furnish_bedroom",
    "furnish_bedroom_suite",
    "furnish_corridor",
    "furnish_dining_room",
    "furnish_gallery",
    "furnish_hallway",
    "furnish_kitchen",
    "furnish_kitchen_area",
    "furnish_library",
    "furnish_living_room",
    "furnish_lounge",
    "furnish_meeting_room",
    "furnish_office_room",
    "furnish_storage",
    "furnish_study",
    "furnish_workspace",
    "jitter_color",
    "place_against",
    "place_armchair",
    "place_bathtub",
    "place_bed",
    "place_chair",
    "place_clock",
    "place_corner_plant",
    "place_desk",
    "place_filing_cabinet",
    "place_floor_basket",
    "place_floor_lamp",
    "place_island",
    "place_items_on",
    "place_kitchen_counter",
    "place_picture",
    "place_shelf",
    "place_sofa",
    "place_stool",
    "place_table",
    "place_toilet",
    "place_tv_cabinet",
    "place_wall_item",
    "place_wash_basin",
    "toward_center",
]
