"""Scene families: kinds of generated layouts, each deterministic by seed.

``FAMILIES`` names them; ``generate_scene(family, seed)`` builds one. Scene specs are
``"family:seed"`` (``"office:3"``), a bare family (seed 0) or plain digits (the apartment).

- ``apartment``: a hallway across a 10 x 10 m plan with five rooms on its two sides
  (``ap_sim.generator``).
- ``office``: a T of long corridors, both ending in dead ends, a row of small rooms (offices,
  kitchenette, restroom) along the main corridor and larger rooms (meeting room, lounge, open
  office, storage) on both sides of the branch; 14-18 x 10.5-13 m.
- ``loft``: one open-plan space of living, dining and kitchen zones (a kitchen island, a
  full-height spur wall, a half-height divider, a pillar) with a closed bedroom and bathroom
  along one side; 11-14 x 8.5-10.5 m, ceiling 3-3.6 m.
- ``ring``: a 3 x 3 grid of rooms without corridors: the eight around the centre are joined
  in a loop (two ways round), the centre room opens to one or two of them; 9-13.5 m a side.

Rooms stand on a floor plan (``ap_sim.floorplan``) and are furnished with the apartment's
pieces (``ap_sim.building``), so every family shares the apartment's classes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from ap_sim.building import (
    MeshBuilder,
    furnish_bathroom,
    furnish_bedroom,
    furnish_bedroom_suite,
    furnish_corridor,
    furnish_dining_room,
    furnish_gallery,
    furnish_kitchen,
    furnish_kitchen_area,
    furnish_library,
    furnish_living_room,
    furnish_lounge,
    furnish_meeting_room,
    furnish_office_room,
    furnish_storage,
    furnish_study,
    furnish_workspace,
)
from ap_sim.errors import SimError
from ap_sim.floorplan import FloorPlan, build_structure
from ap_sim.generator import ApartmentConfig, generate_apartment
from ap_sim.scene import PATTERN_TILES, PATTERN_WOOD, Scene

FAMILIES: tuple[str, ...] = ("apartment", "office", "loft", "ring")
"""Names of the scene families, in documentation order (``"family:seed"`` selects one)."""

_Furnish = Callable[..., None]

_BEDS = ((1.6, 2.1), (1.0, 2.0))
"""Bed sizes (width, length) tried in order: a double, else a single in a small room."""

_KINDS: dict[str, tuple[_Furnish, tuple[float, float, float], int]] = {
    # kind: (furnishing, floor colour, floor pattern)
    "living_room": (furnish_living_room, (0.6, 0.45, 0.3), PATTERN_WOOD),
    "kitchen": (furnish_kitchen, (0.75, 0.75, 0.72), PATTERN_TILES),
    "kitchen_area": (furnish_kitchen_area, (0.72, 0.72, 0.7), PATTERN_TILES),
    "bedroom": (partial(furnish_bedroom, bed_sizes=_BEDS), (0.55, 0.4, 0.28), PATTERN_WOOD),
    "bedroom_suite": (partial(furnish_bedroom_suite, bed_sizes=_BEDS), (0.58, 0.42, 0.3),
                      PATTERN_WOOD),
    "bathroom": (furnish_bathroom, (0.65, 0.75, 0.8), PATTERN_TILES),
    "study": (furnish_study, (0.5, 0.42, 0.35), PATTERN_WOOD),
    "office": (furnish_office_room, (0.45, 0.45, 0.5), PATTERN_WOOD),
    "workspace": (furnish_workspace, (0.5, 0.5, 0.52), PATTERN_WOOD),
    "meeting_room": (furnish_meeting_room, (0.42, 0.4, 0.45), PATTERN_WOOD),
    "lounge": (furnish_lounge, (0.55, 0.45, 0.35), PATTERN_WOOD),
    "dining_room": (furnish_dining_room, (0.6, 0.48, 0.32), PATTERN_WOOD),
    "library": (furnish_library, (0.45, 0.32, 0.22), PATTERN_WOOD),
    "storage": (furnish_storage, (0.6, 0.6, 0.58), PATTERN_TILES),
    "gallery": (furnish_gallery, (0.78, 0.76, 0.72), PATTERN_TILES),
    "corridor": (furnish_corridor, (0.45, 0.35, 0.28), PATTERN_WOOD),
}
"""Room kind -> how it is furnished and what its floor looks like."""


@dataclass(frozen=True)
class PlanConfig:
    """What every floor-plan family shares: ceiling, doorways and walls."""

    ceiling_min: float = 2.6
    """Lowest ceiling, metres (one height per scene, drawn in [min, max])."""
    ceiling_max: float = 3.0
    """Highest ceiling, metres."""
    door_width_min: float = 0.9
    """Narrowest doorway, metres (>= 0.8 so a 0.12 m body inflated by 0.25 m fits)."""
    door_width_max: float = 1.2
    """Widest doorway, metres."""
    door_height: float = 2.1
    """Height of doorways, metres."""
    wall_thickness: float = 0.1
    """Thickness of every wall, metres."""

    def __post_init__(self) -> None:
        if not 2.2 <= self.ceiling_min <= self.ceiling_max <= 5.0:
            raise SimError(
                f"ceiling heights must satisfy 2.2 <= min <= max <= 5; got {self.ceiling_min}, "
                f"{self.ceiling_max}"
            )
        if not 0.8 <= self.door_width_min <= self.door_width_max <= 1.6:
            raise SimError(
                f"door widths must satisfy 0.8 <= min <= max <= 1.6; got "
                f"{self.door_width_min}, {self.door_width_max}"
            )
        if not 1.9 <= self.door_height < self.ceiling_min:
            raise SimError(f"door_height must lie in [1.9, ceiling_min); got {self.door_height}")
        if not 0.02 <= self.wall_thickness <= 0.3:
            raise SimError(f"wall_thickness must lie in [0.02, 0.3]; got {self.wall_thickness}")


def _check_range(name: str, lo: float, hi: float, least: float, most: float) -> None:
    if not least <= lo <= hi <= most:
        raise SimError(f"{name} must satisfy {least} <= min <= max <= {most}; got {lo}, {hi}")


@dataclass(frozen=True)
class OfficeConfig(PlanConfig):
    """Size and proportions of an office floor (``office`` family)."""

    width_min: float = 14.0
    """Smallest extent along x (the main corridor's length), metres."""
    width_max: float = 18.0
    """Largest extent along x, metres."""
    depth_min: float = 10.5
    """Smallest extent along y, metres."""
    depth_max: float = 13.0
    """Largest extent along y, metres."""
    corridor_width_min: float = 1.8
    """Narrowest corridor, metres."""
    corridor_width_max: float = 2.2
    """Widest corridor, metres."""
    office_width: float = 3.2
    """Mean width of the rooms along the main corridor, metres (each 80-125 % of it)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_range("office width", self.width_min, self.width_max, 12.0, 40.0)
        _check_range("office depth", self.depth_min, self.depth_max, 10.5, 30.0)
        _check_range("corridor width", self.corridor_width_min, self.corridor_width_max,
                     1.4, 3.0)
        if not 2.8 <= self.office_width <= 5.0:
            raise SimError(f"office_width must lie in [2.8, 5]; got {self.office_width}")


@dataclass(frozen=True)
class LoftConfig(PlanConfig):
    """Size and proportions of an open-plan loft (``loft`` family)."""

    ceiling_min: float = 3.0
    """Lowest ceiling, metres (lofts are tall)."""
    ceiling_max: float = 3.6
    """Highest ceiling, metres."""
    door_height: float = 2.2
    """Height of doorways, metres."""
    width_min: float = 11.0
    """Smallest extent along x, metres."""
    width_max: float = 14.0
    """Largest extent along x, metres."""
    depth_min: float = 8.5
    """Smallest extent along y, metres."""
    depth_max: float = 10.5
    """Largest extent along y, metres."""
    wing_width_min: float = 3.2
    """Narrowest strip of closed rooms (bedroom, bathroom) along one side, metres."""
    wing_width_max: float = 4.0
    """Widest strip of closed rooms, metres."""
    divider_height: float = 1.1
    """Top of the half-height divider between kitchen and dining zones, metres."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_range("loft width", self.width_min, self.width_max, 10.0, 30.0)
        _check_range("loft depth", self.depth_min, self.depth_max, 8.5, 30.0)
        _check_range("loft wing width", self.wing_width_min, self.wing_width_max, 3.0, 6.0)
        if self.width_min - self.wing_width_max < 7.0:
            raise SimError(
                f"the loft's open space (width_min - wing_width_max) must be >= 7 m; got "
                f"{self.width_min - self.wing_width_max:.2f}"
            )
        if not 0.6 <= self.divider_height <= self.ceiling_min - 1.0:
            raise SimError(
                f"divider_height must lie in [0.6, ceiling_min - 1]; got {self.divider_height}"
            )


@dataclass(frozen=True)
class RingConfig(PlanConfig):
    """Size of a ring of rooms (``ring`` family)."""

    ceiling_min: float = 2.5
    """Lowest ceiling, metres."""
    cell_min: float = 3.0
    """Smallest width or depth of a column or row of the 3 x 3 grid, metres."""
    cell_max: float = 4.5
    """Largest width or depth of a column or row, metres."""
    merge_probability: float = 0.6
    """Chance that two neighbouring rooms of the ring are one large living room."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_range("ring cell size", self.cell_min, self.cell_max, 2.8, 8.0)
        if not 0.0 <= self.merge_probability <= 1.0:
            raise SimError(
                f"merge_probability must lie in [0, 1]; got {self.merge_probability}"
            )


FamilyConfig = ApartmentConfig | OfficeConfig | LoftConfig | RingConfig
"""The configuration of any family."""


def _rng(family: str, seed: int) -> np.random.Generator:
    if isinstance(seed, bool) or int(seed) < 0:
        raise SimError(f"{family} seed must be an integer >= 0; got {seed!r}")
    return np.random.default_rng(int(seed))


def _door_width(rng: np.random.Generator, cfg: PlanConfig) -> float:
    return float(rng.uniform(cfg.door_width_min, cfg.door_width_max))


def _finish(b: MeshBuilder, rng: np.random.Generator, plan: FloorPlan, cfg: PlanConfig,
            name: str) -> Scene:
    """Build the plan's structure, furnish every room by its kind, return the scene."""
    if rng.uniform() < 0.5:
        plan = plan.mirrored_x()
    H = float(rng.uniform(cfg.ceiling_min, cfg.ceiling_max))
    styles = {kind: (color, pattern) for kind, (_, color, pattern) in _KINDS.items()}
    structure = build_structure(b, rng, plan, H, cfg.door_height, cfg.wall_thickness, styles)
    for room in plan.rooms:
        _KINDS[room.kind][0](b, rng, structure.placer(room.name), room.name)
    return b.build(structure.rooms, name=name)


def generate_office(seed: int = 0, config: OfficeConfig | None = None) -> Scene:
    """An office floor: a T of long corridors with dead ends, small and large rooms.

    The main corridor runs the full width; a branch leaves it near one end and runs to the
    far wall. Along the main corridor's other side stand 4-5 small rooms (offices, a
    kitchenette, a restroom; two neighbouring offices may share a door); beside the branch
    two or three large rooms (meeting room, lounge, open office) on one side, two or three
    (storage, offices) on the other, each with a door to a corridor (the large room next to
    the branch may have one to each, closing a loop).

    Args:
        seed: random seed; the same seed and config give the same scene.
        config: sizes; defaults to ``OfficeConfig()``.

    Returns:
        The scene, named ``office_<seed>``.
    """
    cfg = config or OfficeConfig()
    rng = _rng("office", seed)
    W = float(rng.uniform(cfg.width_min, cfg.width_max))
    D = float(rng.uniform(cfg.depth_min, cfg.depth_max))
    cw = float(rng.uniform(cfg.corridor_width_min, cfg.corridor_width_max))
    y0 = min(float(rng.uniform(3.0, 3.8)), D - cw - 5.0)  # south rooms' depth
    y1 = y0 + cw
    we = float(rng.uniform(3.0, 4.2))  # east wing width
    xb = W - cw - we  # branch corridor x in [xb, xb + cw]
    plan = FloorPlan(W, D)
    plan.add_room("corridor", "corridor", (0.0, y0), (W, y1))
    plan.add_room("corridor_branch", "corridor", (xb, y1), (xb + cw, D))
    plan.open_between("corridor", "corridor_branch")

    # South row of small rooms.
    n = max(4, int(round(W / cfg.office_width)))
    weights = rng.uniform(0.8, 1.25, n)
    xs = np.concatenate([[0.0], np.cumsum(weights) / weights.sum() * W])
    kinds = ["office"] * n
    special = rng.choice(n, size=2, replace=False)
    kinds[int(special[0])] = "kitchen"
    kinds[int(special[1])] = "bathroom"
    names, k_office = [], 0
    for i, kind in enumerate(kinds):
        if kind == "office":
            k_office += 1
            name = f"office_{k_office}"
        else:
            name = {"kitchen": "kitchenette", "bathroom": "restroom"}[kind]
        names.append(name)
        plan.add_room(name, kind, (float(xs[i]), 0.0), (float(xs[i + 1]), y0))
        plan.connect(name, "corridor", _door_width(rng, cfg), rng)
    pairs = [i for i in range(n - 1) if kinds[i] == kinds[i + 1] == "office"]
    if pairs and rng.uniform() < 0.6:
        i = pairs[int(rng.integers(len(pairs)))]
        plan.connect(names[i], names[i + 1], _door_width(rng, cfg), rng)

    # Large rooms on the long side of the branch.
    big = (("meeting_room", "meeting_room"), ("lounge", "lounge"), ("open_office", "workspace"))
    m = 2 if xb < 10.0 else 3
    order = [big[int(k)] for k in rng.permutation(3)[:m]]
    weights = rng.uniform(0.8, 1.25, m)
    xs = np.concatenate([[0.0], np.cumsum(weights) / weights.sum() * xb])
    for i, (name, kind) in enumerate(order):
        plan.add_room(name, kind, (float(xs[i]), y1), (float(xs[i + 1]), D))
        plan.connect(name, "corridor", _door_width(rng, cfg), rng)
    if rng.uniform() < 0.5:
        plan.connect(order[-1][0], "corridor_branch", _door_width(rng, cfg), rng)

    # The wing beyond the branch: two or three rooms stacked along it.
    k = 2 if D - y1 < 7.5 else 3
    ys = np.linspace(y1, D, k + 1)
    wing = ["storage"] + [f"office_{k_office + j + 1}" for j in range(k - 1)]
    for j, name in enumerate(rng.permutation(wing)):
        name = str(name)
        plan.add_room(name, "storage" if name == "storage" else "office",
                      (xb + cw, float(ys[j])), (W, float(ys[j + 1])))
        plan.connect(name, "corridor_branch", _door_width(rng, cfg), rng)
    return _finish(MeshBuilder(rng), rng, plan, cfg, f"office_{int(seed)}")


def generate_loft(seed: int = 0, config: LoftConfig | None = None) -> Scene:
    """An open-plan loft: living, dining and kitchen zones, a closed bedroom and bathroom.

    The zones share one space: a full-height spur wall half separates the kitchen from the
    living zone, a half-height divider the kitchen from the dining zone, and a pillar stands
    on the boundary between dining and living. The kitchen has a counter along the wall and
    an island with stools. The bedroom opens to the living zone; the bathroom either to the
    bedroom (en suite, a dead end) or to the dining zone.

    Args:
        seed: random seed; the same seed and config give the same scene.
        config: sizes; defaults to ``LoftConfig()``.

    Returns:
        The scene, named ``loft_<seed>``.
    """
    cfg = config or LoftConfig()
    rng = _rng("loft", seed)
    W = float(rng.uniform(cfg.width_min, cfg.width_max))
    D = float(rng.uniform(cfg.depth_min, cfg.depth_max))
    xr = W - float(rng.uniform(cfg.wing_width_min, cfg.wing_width_max))
    yb = float(rng.uniform(2.6, 3.2))  # bathroom | bedroom
    ys = float(rng.uniform(0.45, 0.55)) * D  # kitchen and dining | living
    xk = float(rng.uniform(0.45, 0.55)) * xr  # kitchen | dining
    plan = FloorPlan(W, D)
    plan.add_room("living_area", "living_room", (0.0, ys), (xr, D))
    plan.add_room("kitchen_area", "kitchen_area", (0.0, 0.0), (xk, ys))
    plan.add_room("dining_area", "dining_room", (xk, 0.0), (xr, ys))
    plan.add_room("bedroom", "bedroom_suite", (xr, yb), (W, D))
    plan.add_room("bathroom", "bathroom", (xr, 0.0), (W, yb))
    for a, c in (("living_area", "kitchen_area"), ("living_area", "dining_area"),
                 ("kitchen_area", "dining_area")):
        plan.open_between(a, c)
    plan.add_partition(0, ys, 0.0, float(rng.uniform(0.4, 0.6)) * xk)  # spur wall
    plan.add_partition(1, xk, 0.0, float(rng.uniform(0.45, 0.6)) * ys, cfg.divider_height)
    px = float(rng.uniform(xk + 1.2, xr - 1.2))
    plan.add_pillar((px - 0.18, ys - 0.18), (px + 0.18, ys + 0.18))
    plan.connect("bedroom", "living_area", _door_width(rng, cfg), rng)
    if rng.uniform() < 0.5:
        plan.connect("bathroom", "bedroom", _door_width(rng, cfg), rng)
    else:
        plan.connect("bathroom", "dining_area", _door_width(rng, cfg), rng)
    return _finish(MeshBuilder(rng), rng, plan, cfg, f"loft_{int(seed)}")


_RING = ((0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 1))
"""Grid cells (column, row) around the centre, in order round the ring."""


def generate_ring(seed: int = 0, config: RingConfig | None = None) -> Scene:
    """A ring of rooms: a 3 x 3 grid whose outer rooms are joined in a loop.

    Each outer room has a doorway to both neighbours round the ring, so every room can be
    reached two ways; there is no corridor. Two neighbouring outer rooms may be one large
    living room. The centre room (gallery, storage or bathroom) opens to one or two of the
    middle rooms of the sides.

    Args:
        seed: random seed; the same seed and config give the same scene.
        config: sizes; defaults to ``RingConfig()``.

    Returns:
        The scene, named ``ring_<seed>``.
    """
    cfg = config or RingConfig()
    rng = _rng("ring", seed)
    cols = np.concatenate([[0.0], np.cumsum(rng.uniform(cfg.cell_min, cfg.cell_max, 3))])
    rows = np.concatenate([[0.0], np.cumsum(rng.uniform(cfg.cell_min, cfg.cell_max, 3))])
    plan = FloorPlan(float(cols[-1]), float(rows[-1]))

    def rect(cells) -> tuple[tuple[float, float], tuple[float, float]]:
        i0, i1 = min(c[0] for c in cells), max(c[0] for c in cells)
        j0, j1 = min(c[1] for c in cells), max(c[1] for c in cells)
        return (float(cols[i0]), float(rows[j0])), (float(cols[i1 + 1]), float(rows[j1 + 1]))

    groups: list[list[tuple[int, int]]] = [[c] for c in _RING]
    merged = -1
    if rng.uniform() < cfg.merge_probability:
        k = 2 * int(rng.integers(4)) + 1  # a side's middle cell and the corner after it
        j = (k + 1) % len(groups)
        groups[k].extend(groups.pop(j))
        merged = k if j > k else k - 1
    center = str(rng.choice(["gallery", "storage", "bathroom"]))
    pool = ["kitchen", "bedroom", "study", "dining_room", "library", "lounge", "bathroom",
            "guest_room"]
    if center == "bathroom":
        pool[pool.index("bathroom")] = "gallery"
    pool = [pool[int(i)] for i in rng.permutation(len(pool))]
    names = []
    for k, cells in enumerate(groups):
        name = "living_room" if k == merged else pool.pop()
        kind = "bedroom" if name == "guest_room" else name
        plan.add_room(name, kind, *rect(cells))
        names.append(name)
    plan.add_room(center, center, *rect([(1, 1)]))
    for k, name in enumerate(names):
        plan.connect(name, names[(k + 1) % len(names)], _door_width(rng, cfg), rng)
    sides = [name for name, cells in zip(names, groups, strict=True)
             if any(c in cells for c in ((1, 0), (2, 1), (1, 2), (0, 1)))]
    n_doors = 1 if center == "bathroom" else 2
    for k in rng.choice(len(sides), size=n_doors, replace=False):
        plan.connect(center, sides[int(k)], _door_width(rng, cfg), rng)
    return _finish(MeshBuilder(rng), rng, plan, cfg, f"ring_{int(seed)}")


_GENERATORS: dict[str, tuple[Callable[..., Scene], type]] = {
    "apartment": (generate_apartment, ApartmentConfig),
    "office": (generate_office, OfficeConfig),
    "loft": (generate_loft, LoftConfig),
    "ring": (generate_ring, RingConfig),
}


def family_names() -> str:
    """The families as a comma-separated list, for messages."""
    return ", ".join(FAMILIES)


def generate_scene(family: str, seed: int = 0, config: FamilyConfig | None = None) -> Scene:
    """Generate a scene of a family.

    Args:
        family: one of ``FAMILIES``.
        seed: random seed (>= 0); the same family, seed and config give the same scene.
        config: the family's configuration (``ApartmentConfig``, ``OfficeConfig``,
            ``LoftConfig`` or ``RingConfig``); None for its defaults.

    Returns:
        The scene, named ``<family>_<seed>``.
    """
    entry = _GENERATORS.get(str(family).strip().lower())
    if entry is None:
        raise SimError(f"unknown scene family '{family}'; the families are {family_names()}")
    generate, config_type = entry
    if config is not None and not isinstance(config, config_type):
        raise SimError(
            f"scene family '{family}' takes a {config_type.__name__}; got "
            f"{type(config).__name__}"
        )
    return generate(int(seed), config)


__all__ = [
    "FAMILIES",
    "FamilyConfig",
    "LoftConfig",
    "OfficeConfig",
    "PlanConfig",
    "RingConfig",
    "family_names",
    "generate_loft",
    "generate_office",
    "generate_ring",
    "generate_scene",
]
