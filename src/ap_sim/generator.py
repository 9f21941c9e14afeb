"""Procedural multi-room apartments, deterministic by seed (the ``apartment`` scene family).

The layout is a hallway across the apartment with rooms on both sides (living room and
kitchen on one side; bedroom, bathroom and office on the other), joined by doorways. Walls,
floors, ceilings and furniture are boxes or compositions of boxes (beds with headboards,
tables with legs, shelves with books), each face with a base colour and a procedural
pattern. Tall furniture stands against walls and away from doorways, so the free space at
flight height connects every room; small objects stand on tables and shelves, and some hide
behind sofas, beds and cabinets or in corners. The building blocks live in
``ap_sim.building``; the other scene families in ``ap_sim.families``.

:func:`generate_apartment` runs six stages, each a function here: :func:`plan_layout`
(ceiling height, wall positions), :func:`place_doorways`, :func:`build_walls`,
:func:`build_floors_and_ceiling`, :func:`doorway_keepouts` and :func:`furnish_rooms`; the
mesh builder then assembles the scene.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from ap_sim.building import (
    CLASS_NAMES,
    MeshBuilder,
    Placer,
    furnish_bathroom,
    furnish_bedroom,
    furnish_hallway,
    furnish_kitchen,
    furnish_living_room,
    furnish_study,
    jitter_color,
)
from ap_sim.errors import SimError
from ap_sim.floorplan import DOOR_CLEARANCE, DOOR_END_MARGIN, DOOR_SIDE_CLEARANCE
from ap_sim.scene import (
    PATTERN_PLASTER,
    PATTERN_TILES,
    PATTERN_WOOD,
    Room,
    Scene,
)

__all__ = [
    "CEILING_COLOR",
    "CLASS_NAMES",
    "FLOOR_STYLES",
    "WALL_COLOR",
    "ApartmentConfig",
    "ApartmentLayout",
    "Doorways",
    "build_floors_and_ceiling",
    "build_walls",
    "doorway_keepouts",
    "furnish_rooms",
    "generate_apartment",
    "place_doorways",
    "plan_layout",
]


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


FLOOR_STYLES: dict[str, tuple[tuple[float, float, float], int]] = {
    "living_room": ((0.6, 0.45, 0.3), PATTERN_WOOD),
    "kitchen": ((0.75, 0.75, 0.72), PATTERN_TILES),
    "bedroom": ((0.55, 0.4, 0.28), PATTERN_WOOD),
    "bathroom": ((0.65, 0.75, 0.8), PATTERN_TILES),
    "office": ((0.5, 0.42, 0.35), PATTERN_WOOD),
    "hallway": ((0.45, 0.35, 0.28), PATTERN_WOOD),
}
"""Room -> (base floor colour, floor pattern); each room's colour is jittered per seed."""

WALL_COLOR = (0.86, 0.84, 0.78)
"""Base colour of the walls (jittered per seed)."""
CEILING_COLOR = (0.92, 0.92, 0.9)
"""Colour of every ceiling."""

_Rect = tuple[tuple[float, float], tuple[float, float]]
_Doors = list[tuple[float, float]]


@dataclass(frozen=True)
class ApartmentLayout:
    """Where the walls of one apartment stand (the first stage, :func:`plan_layout`)."""

    height: float
    """Ceiling height, metres."""
    y_hall_south: float
    """y of the wall between the hallway and the south rooms (bedroom, bathroom, office)."""
    y_hall_north: float
    """y of the wall between the hallway and the north rooms (living room, kitchen)."""
    x_north: float
    """x of the wall between the living room and the kitchen."""
    x_south_1: float
    """x of the wall between the bedroom and the bathroom."""
    x_south_2: float
    """x of the wall between the bathroom and the office."""
    rects: dict[str, _Rect]
    """Room name -> ((x0, y0), (x1, y1)) on the wall centre lines: living_room, kitchen,
    bedroom, bathroom, office, hallway (the order rooms, floors and ceilings are built in)."""

    def rooms(self) -> tuple[Room, ...]:
        """The scene's room boxes, floor to ceiling, in ``rects`` order."""
        H = self.height
        return tuple(
            Room(name, np.array([[lo[0], lo[1], 0.0], [hi[0], hi[1], H]]))
            for name, (lo, hi) in self.rects.items()
        )


@dataclass(frozen=True)
class Doorways:
    """The doorways of each interior wall with doors (:func:`place_doorways`).

    Each doorway is (centre along its wall, width), metres.
    """

    hall_north: _Doors
    """In the hallway's north wall (``y = y_hall_north``): to the living room, the kitchen."""
    hall_south: _Doors
    """In the hallway's south wall (``y = y_hall_south``): to the bedroom, bathroom, office."""
    living_kitchen: _Doors
    """In the wall ``x = x_north`` between the living room and the kitchen."""


def plan_layout(rng: np.random.Generator, cfg: ApartmentConfig) -> ApartmentLayout:
    """Stage 1: the ceiling height and the wall positions (draws five numbers from ``rng``).

    The hallway runs along x across the plan; the living room and kitchen lie north of it,
    the bedroom, bathroom and office south of it.
    """
    W, D = cfg.width, cfg.depth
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
    return ApartmentLayout(H, y_h0, y_h1, x_n, x_s1, x_s2, rects)


def place_doorways(rng: np.random.Generator, cfg: ApartmentConfig,
                   layout: ApartmentLayout) -> Doorways:
    """Stage 2: one doorway from the hallway into each room, and living room <-> kitchen.

    Widths are drawn from the config's range (the bathroom's is capped by its width); each
    doorway keeps ``DOOR_END_MARGIN`` of wall on both sides.
    """
    W, D = cfg.width, cfg.depth
    y_h1 = layout.y_hall_north
    x_n, x_s1, x_s2 = layout.x_north, layout.x_south_1, layout.x_south_2

    def door_width() -> float:
        return float(rng.uniform(cfg.door_width_min, cfg.door_width_max))

    def door_in(a: float, b: float, width: float) -> tuple[float, float]:
        m = DOOR_END_MARGIN
        c = float(rng.uniform(a + m + width / 2, b - m - width / 2))
        return c, width

    doors_y_h1 = [door_in(0.0, x_n, door_width()), door_in(x_n, W, door_width())]
    doors_y_h0 = [
        door_in(0.0, x_s1, door_width()),
        door_in(x_s1, x_s2, min(door_width(), x_s2 - x_s1 - 0.75)),
        door_in(x_s2, W, door_width()),
    ]
    doors_x_n = [door_in(y_h1, D, door_width())]  # living room <-> kitchen
    return Doorways(doors_y_h1, doors_y_h0, doors_x_n)


def _wall_x(b: MeshBuilder, cfg: ApartmentConfig, H: float, color, y: float, x0: float,
            x1: float, doors: _Doors, oid: int) -> None:
    """A wall along x at ``y`` from ``x0`` to ``x1``, with a gap and a lintel per doorway."""
    t = cfg.wall_thickness
    cuts = sorted(doors)
    x = x0
    for c, w in cuts:
        if c - w / 2 > x:
            b.box(oid, [x, y - t / 2, 0.0], [c - w / 2, y + t / 2, H], color, PATTERN_PLASTER)
        b.box(oid, [c - w / 2, y - t / 2, cfg.door_height], [c + w / 2, y + t / 2, H],
              color, PATTERN_PLASTER)
        x = c + w / 2
    if x1 > x:
        b.box(oid, [x, y - t / 2, 0.0], [x1, y + t / 2, H], color, PATTERN_PLASTER)


def _wall_y(b: MeshBuilder, cfg: ApartmentConfig, H: float, color, x: float, y0: float,
            y1: float, doors: _Doors, oid: int) -> None:
    """A wall along y at ``x`` from ``y0`` to ``y1``, with a gap and a lintel per doorway."""
    t = cfg.wall_thickness
    y = y0
    for c, w in sorted(doors):
        if c - w / 2 > y:
            b.box(oid, [x - t / 2, y, 0.0], [x + t / 2, c - w / 2, H], color, PATTERN_PLASTER)
        b.box(oid, [x - t / 2, c - w / 2, cfg.door_height], [x + t / 2, c + w / 2, H],
              color, PATTERN_PLASTER)
        y = c + w / 2
    if y1 > y:
        b.box(oid, [x - t / 2, y, 0.0], [x + t / 2, y1, H], color, PATTERN_PLASTER)


def build_walls(b: MeshBuilder, rng: np.random.Generator, cfg: ApartmentConfig,
                layout: ApartmentLayout, doors: Doorways) -> None:
    """Stage 3: every wall, one object ``walls`` of one jittered plaster colour.

    The four exterior walls are closed; the interior ones have the doorways cut out (a gap
    up to ``door_height`` with a lintel above).
    """
    W, D, t, H = cfg.width, cfg.depth, cfg.wall_thickness, layout.height
    y_h0, y_h1 = layout.y_hall_south, layout.y_hall_north
    x_n, x_s1, x_s2 = layout.x_north, layout.x_south_1, layout.x_south_2
    wall_color = jitter_color(rng, WALL_COLOR, 0.05)
    wall_id = b.new_object("wall", "walls")
    along_x = partial(_wall_x, b, cfg, H, wall_color)
    along_y = partial(_wall_y, b, cfg, H, wall_color)
    # Exterior walls (closed), then the interior ones.
    along_x(0.0, -t / 2, W + t / 2, [], wall_id)
    along_x(D, -t / 2, W + t / 2, [], wall_id)
    along_y(0.0, t / 2, D - t / 2, [], wall_id)
    along_y(W, t / 2, D - t / 2, [], wall_id)
    along_x(y_h1, t / 2, W - t / 2, doors.hall_north, wall_id)
    along_x(y_h0, t / 2, W - t / 2, doors.hall_south, wall_id)
    along_y(x_n, y_h1 + t / 2, D - t / 2, doors.living_kitchen, wall_id)
    along_y(x_s1, t / 2, y_h0 - t / 2, [], wall_id)
    along_y(x_s2, t / 2, y_h0 - t / 2, [], wall_id)


def build_floors_and_ceiling(b: MeshBuilder, rng: np.random.Generator, cfg: ApartmentConfig,
                             layout: ApartmentLayout, doors: Doorways) -> None:
    """Stage 4: one floor object per room (``FLOOR_STYLES``, jittered) and one ceiling.

    Floors and ceilings end at the wall faces (no surface runs through a wall, so the inside
    of a wall is a closed solid); door thresholds get their own floor pieces, in the
    hallway's floor (hallway doors) and the living room's (its door to the kitchen).
    """
    t, H = cfg.wall_thickness, layout.height
    y_h0, y_h1, x_n = layout.y_hall_south, layout.y_hall_north, layout.x_north
    for name, (lo, hi) in layout.rects.items():
        fid = b.new_object("floor", f"{name}/floor")
        color, pat = FLOOR_STYLES[name]
        color = jitter_color(rng, color, 0.04)
        b.quad_up(fid, (lo[0] + t / 2, lo[1] + t / 2), (hi[0] - t / 2, hi[1] - t / 2), 0.0,
                  color, pat)
        if name == "hallway":
            for y, wall_doors in ((y_h1, doors.hall_north), (y_h0, doors.hall_south)):
                for c, w in wall_doors:
                    b.quad_up(fid, (c - w / 2, y - t / 2), (c + w / 2, y + t / 2), 0.0, color,
                              pat)
        if name == "living_room":
            for c, w in doors.living_kitchen:
                b.quad_up(fid, (x_n - t / 2, c - w / 2), (x_n + t / 2, c + w / 2), 0.0, color,
                          pat)
    cid = b.new_object("ceiling", "ceiling")
    for lo, hi in layout.rects.values():
        b.quad_up(cid, (lo[0] + t / 2, lo[1] + t / 2), (hi[0] - t / 2, hi[1] - t / 2), H,
                  CEILING_COLOR, PATTERN_PLASTER, down=True)


def doorway_keepouts(layout: ApartmentLayout,
                     doors: Doorways) -> list[tuple[np.ndarray, np.ndarray]]:
    """Stage 5: footprints no furniture may take: ``DOOR_CLEARANCE`` in front of each doorway.

    Returns:
        (lo, hi) xy footprints, both sides of each doorway's wall, ``DOOR_SIDE_CLEARANCE``
        wider than the doorway.
    """
    y_h0, y_h1, x_n = layout.y_hall_south, layout.y_hall_north, layout.x_north
    d, s = DOOR_CLEARANCE, DOOR_SIDE_CLEARANCE
    keep: list[tuple[np.ndarray, np.ndarray]] = []
    for y, wall_doors in ((y_h1, doors.hall_north), (y_h0, doors.hall_south)):
        for c, w in wall_doors:
            keep.append((np.array([c - w / 2 - s, y - d]), np.array([c + w / 2 + s, y + d])))
    for c, w in doors.living_kitchen:
        keep.append((np.array([x_n - d, c - w / 2 - s]), np.array([x_n + d, c + w / 2 + s])))
    return keep


_FURNISH: tuple[tuple[str, Callable[..., None]], ...] = (
    ("living_room", furnish_living_room),
    ("kitchen", furnish_kitchen),
    ("bedroom", furnish_bedroom),
    ("bathroom", furnish_bathroom),
    ("office", furnish_study),
    ("hallway", furnish_hallway),
)
"""Room -> its furnishing (``ap_sim.building``), in the order the rooms are furnished."""


def furnish_rooms(b: MeshBuilder, rng: np.random.Generator, cfg: ApartmentConfig,
                  layout: ApartmentLayout, keep: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Stage 6: furniture and small objects in every room, clear of the doorway keep-outs.

    Each room gets a :class:`~ap_sim.building.Placer` over its floor inside the walls.
    """
    t = cfg.wall_thickness
    for name, furnish in _FURNISH:
        lo, hi = layout.rects[name]
        inner = ((lo[0] + t / 2, lo[1] + t / 2), (hi[0] - t / 2, hi[1] - t / 2))
        furnish(b, rng, Placer(inner, keep), name)


def generate_apartment(seed: int = 0, config: ApartmentConfig | None = None) -> Scene:
    """Generate an apartment: five rooms and a hallway, furnished, deterministic by seed.

    The stages, in the order they draw from the seed's random generator: :func:`plan_layout`,
    :func:`place_doorways`, :func:`build_walls`, :func:`build_floors_and_ceiling`,
    :func:`doorway_keepouts` (draws nothing), :func:`furnish_rooms`; then the mesh is
    assembled into the scene.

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
    layout = plan_layout(rng, cfg)
    doors = place_doorways(rng, cfg, layout)
    b = MeshBuilder(rng)
    build_walls(b, rng, cfg, layout, doors)
    build_floors_and_ceiling(b, rng, cfg, layout, doors)
    furnish_rooms(b, rng, cfg, layout, doorway_keepouts(layout, doors))
    return b.build(layout.rooms(), name=f"apartment_{int(seed)}")
