"""Procedural multi-room apartments, deterministic by seed (the ``apartment`` scene family).

The layout is a hallway across the apartment with rooms on both sides (living room and
kitchen on one side; bedroom, bathroom and office on the other), joined by doorways. Walls,
floors, ceilings and furniture are boxes or compositions of boxes (beds with headboards,
tables with legs, shelves with books), each face with a base colour and a procedural
pattern. Tall furniture stands against walls and away from doorways, so the free space at
flight height connects every room; small objects stand on tables and shelves, and some hide
behind sofas, beds and cabinets or in corners. The building blocks live in
``ap_sim.building``; the other scene families in ``ap_sim.families``.
"""

from __future__ import annotations

from dataclasses import dataclass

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
from ap_sim.scene import (
    PATTERN_PLASTER,
    PATTERN_TILES,
    PATTERN_WOOD,
    Room,
    Scene,
)

__all__ = ["CLASS_NAMES", "ApartmentConfig", "generate_apartment"]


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

    b = MeshBuilder(rng)
    wall_color = jitter_color(rng, (0.86, 0.84, 0.78), 0.05)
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
        color = jitter_color(rng, color, 0.04)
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

    def placer(name: str) -> Placer:
        lo, hi = rects[name]
        inner = ((lo[0] + t / 2, lo[1] + t / 2), (hi[0] - t / 2, hi[1] - t / 2))
        return Placer(inner, keep)

    furnish_living_room(b, rng, placer("living_room"), "living_room")
    furnish_kitchen(b, rng, placer("kitchen"), "kitchen")
    furnish_bedroom(b, rng, placer("bedroom"), "bedroom")
    furnish_bathroom(b, rng, placer("bathroom"), "bathroom")
    furnish_study(b, rng, placer("office"), "office")
    furnish_hallway(b, rng, placer("hallway"), "hallway")
    return b.build(rooms, name=f"apartment_{int(seed)}")
