"""Frontier / frequency exploration from the pure cores, without ROS: collisions and stalls.

Reproduces what the ``ap_sim`` and ``ap_planner`` nodes do for a baseline planner, frame by
frame, in one process:

* the scene (``load_scene(seed, ApartmentConfig)``), the spawn of ``ap_sim.node`` (free cell
  nearest the centre of the largest room with ``collision_radius + 0.25`` m clearance, yaw 0),
  the 160x120, 90 degree camera, the flight of ``plan_flight`` at the profile's camera rate
  with its collision sweep, the initial ``spin_states`` turn;
* the planner's ``ObservedGrid`` with the geometry of the mapper's occupancy slice
  (``VoxelIndexer(scene.bounds, voxel_size)``: origin = the float32 lower corner, shape
  ``ceil(extent / voxel)``; 2-D slice rows = y), every flown frame's depth integrated before
  the next plan (the node integrates frames as they arrive and plans after the terminal
  status);
* ``BaselinePlanner.plan(body position, body yaw)`` and the message the node publishes:
  ``rec.trajectory.to_sampled_states(sample_rate)``, which the sim interpolates (Hermite).
  Like the node, iteration ``max_iterations`` is planned but not flown.

Every collision the sim reports is diagnosed against the grid the planner had when it planned
(cell states around the contact, the exact mesh distance of the polynomial and of the flown
Hermite curve, the start-clearance exemption, hit/pass counts of the obstacle's cells).
Spin-in-place iterations are logged with their warning and the length of each run of them.

Run::

    .venv/bin/python benchmarks/core_explore.py --scenes 0 1 2 --planners frontier frequency
    .venv/bin/python benchmarks/core_explore.py --scenes 0 --size 8x12 --iterations 40 -v
    .venv/bin/python benchmarks/core_explore.py --scenes office:0 ring:0 --fix recommended

``--scenes`` takes generator seeds (``--size WxD`` sets the apartment) or any ``load_scene``
spec (``office:0``, ``loft:0``, ``ring:0``, a mesh). ``--fix`` swaps in corrected copies of
planner functions (monkeypatched; ``src/`` is not touched) to test a proposed fix:

* ``none``: the code as it is;
* ``unknown-margin`` / ``unknown-margin4``: cells with an unknown 8- (4-) neighbour are not
  traversable; frontier goals set back by two cells;
* ``nonfree-margin``: cells with any unknown *or occupied* 8-neighbour are not traversable
  (on top of the occupied dilation); frontier goals set back;
* ``start-prefix``: only the leading samples before the first traversable one are exempt
  near the start (and only in known-free cells or the start cell);
* ``recommended``: ``nonfree-margin`` + frontier clusters grown by two cells + ``start-prefix``;
  ``recommended-wide``: the same with two cells of margin around unknown space.

The frequency goal draw is floored against its ``ValueError`` (see
:func:`frequency_distribution_floored`) unless ``--frequency-crash``. ``--json PATH`` writes
every record; ``-v`` prints every iteration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy import ndimage
from trimesh.triangles import closest_point

import ap_planner.baselines as baselines_mod
import ap_planner.planner as planner_mod
from ap_msgs_py.occupancy import GridMap
from ap_planner.baselines import BaselinePlanner, ObservedGrid
from ap_planner.config import PlannerConfig
from ap_planner.grid import PlanningGrid
from ap_sim.camera import RaycastCamera, intrinsics_from_hfov
from ap_sim.config import SimConfig
from ap_sim.errors import SimError
from ap_sim.flight import FlightConfig, FlightPlan, _hermite, plan_flight, spin_states
from ap_sim.generator import ApartmentConfig
from ap_sim.ground_truth import default_spawn
from ap_sim.loaders import load_scene
from ap_sim.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
PROFILES = ROOT / "launch_scripts" / "profiles"


# ---------------------------------------------------------------------------- set-up


def load_profile(name: str) -> dict[str, dict[str, Any]]:
    """Sections sim / mapper / planner / run of a launch profile (name or YAML path)."""
    path = Path(name) if name.endswith((".yaml", ".yml")) else PROFILES / f"{name}.yaml"
    data = yaml.safe_load(path.read_text()) or {}
    return {k: dict(data.get(k) or {}) for k in ("sim", "mapper", "planner", "run")}


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def mapper_slice_geometry(scene: Scene, voxel_size: float, flight_height: float) -> GridMap:
    """An all-unknown GridMap with the geometry of the mapper's ``/mapper/occupancy`` slice.

    The mapper's voxel grid is ``VoxelIndexer(bounds_min, bounds_max, voxel_size)`` over the
    scene bounds (float32 corner, ``ceil((hi - lo) / v - 1e-6)`` voxels per axis);
    ``height_slice`` transposes its (X, Y) layer to rows = y.
    """
    from ap_mapper.occupancy import VoxelIndexer  # torch, but no ROS

    lo, hi = (np.asarray(b, dtype=np.float64).tolist() for b in scene.bounds)
    vox = VoxelIndexer(lo, hi, voxel_size)
    origin = vox.bounds_min.tolist()
    nx, ny = vox.shape[0], vox.shape[1]
    data = np.full((ny, nx), -1, dtype=np.int8)
    return GridMap(data, float(voxel_size), np.array([origin[0], origin[1], flight_height]))


def body_yaw(R: np.ndarray) -> float:
    """Yaw of the body x axis (what the planner reads from the odometry quaternion)."""
    return float(math.atan2(R[1, 0], R[0, 0]))


# ---------------------------------------------------------------------------- records


@dataclass
class Collision:
    """One collision the sim reported, with its diagnosis against the planning-time grid."""

    scene: str
    planner: str
    iteration: int
    t: float
    point: list[float]
    start: list[float]
    goal: list[float]
    start_dist_xy: float
    exempt_by_start_clearance: bool
    surface_point: list[float]
    surface_z_in_band: bool
    surface_object: str
    poly_min_dist: float
    hermite_min_dist: float
    poly_collides: bool
    point_cell_state: str
    surface_cell_state: str
    surface_cell_hits: int
    surface_cell_passes: int
    body_disk_states: dict[str, int]
    gap_to_nonfree_cell: float
    """Distance (m) from the collision point to the nearest cell that is not known free."""
    gap_to_occupied_cell: float
    """Distance (m) from the collision point to the nearest occupied cell."""
    surface_gap_to_nonfree_cell: float
    """Distance (m) from the touched surface point to the nearest cell not known free (0 when
    its own cell is not free): how far into known free space the unseen surface reached."""
    check_without_exemption: list[float] | None
    cause: str
    waypoints: list[list[float]] = field(default_factory=list)
    """The chosen candidate's shortcut waypoints (xy), m."""
    patch: dict[str, Any] = field(default_factory=dict)
    """5x5 cells around the surface point's cell (rows = +y upward as printed top to bottom
    = increasing row): planning-grid state letters (T traversable, f free-inflated,
    O occupied, ? unknown), hits and passes."""


@dataclass
class IterationLog:
    """One planning iteration."""

    iteration: int
    spin: bool
    warning: str
    duration: float
    collided: bool
    rejected: str = ""
    plan_s: float = 0.0
    clearance: float = math.nan
    """Least exact distance (m) from the flown path (Hermite, every <= 1 cm) to the mesh,
    up to the collision stop; nan for a spin in place."""


@dataclass
class RunResult:
    """One exploration."""

    scene: str
    planner: str
    fix: str
    iterations: list[IterationLog] = field(default_factory=list)
    collisions: list[Collision] = field(default_factory=list)
    distance: float = 0.0
    wall_s: float = 0.0
    terminated: str = ""
    coverage: float = math.nan
    """Fraction of the ground-truth free space at flight height (5 cm cells, body radius)
    that lies in cells the planner's map holds as known free at the end."""
    sources: dict[str, str] = field(default_factory=dict)
    """Paths and short hashes of the planner modules this run imported."""

    def spin_runs(self) -> list[int]:
        """Lengths of the runs of consecutive spin-in-place iterations."""
        runs, n = [], 0
        for it in self.iterations:
            if it.spin:
                n += 1
            elif n:
                runs.append(n)
                n = 0
        if n:
            runs.append(n)
        return runs


# ---------------------------------------------------------------------------- diagnosis


STATE_NAMES = {-1: "unknown", 0: "free", 100: "occupied"}


def _cell_state(grid: PlanningGrid, rc: np.ndarray) -> str:
    if not grid.inside(rc):
        return "outside"
    i, j = int(rc[0]), int(rc[1])
    if grid.traversable[i, j]:
        return "traversable"
    if grid.free[i, j]:
        return "free-inflated"
    if grid.occupied[i, j]:
        return "occupied"
    return "unknown"


def _gap_to_mask(grid: PlanningGrid, xy: np.ndarray, mask: np.ndarray) -> float:
    """Distance (m) from xy to the nearest cell of ``mask`` (rectangle distance)."""
    rc = np.argwhere(mask)
    if len(rc) == 0:
        return math.inf
    res = grid.resolution
    lo = grid.origin[None, :] + rc[:, ::-1] * res
    hi = lo + res
    d = np.maximum(np.maximum(lo - xy[None, :], 0.0), xy[None, :] - hi)
    return float(np.sqrt((np.maximum(d, 0.0) ** 2).sum(axis=1)).min())


def nearest_surface(scene: Scene, p: np.ndarray) -> tuple[np.ndarray, int]:
    """Closest mesh point to p and its face index (brute force: the scenes are small)."""
    tris = scene.vertices[scene.faces]
    q = closest_point(tris, np.repeat(p[None], len(tris), axis=0))
    d = np.linalg.norm(q - p[None], axis=1)
    k = int(np.argmin(d))
    return q[k], k


def _first_bad_sample(traj, grid: PlanningGrid) -> np.ndarray | None:
    """First position (every ~1 cm) of the path outside the traversable cells, no exemption."""
    dur = traj.path_duration
    if dur <= 0:
        return None
    xy = traj.sample(np.linspace(0.0, dur, max(2, int(dur * 50)))).position[:, :2]
    rc = grid.world_to_cell(xy)
    ok = grid.inside(rc)
    ok[ok] = grid.traversable[rc[ok, 0], rc[ok, 1]]
    return None if ok.all() else xy[int(np.argmin(ok))]


def diagnose(
    scene: Scene,
    planner: str,
    iteration: int,
    grid: PlanningGrid,
    observed: ObservedGrid,
    rec,
    states,
    fp: FlightPlan,
    start: np.ndarray,
    cfg: PlannerConfig,
    radius: float,
) -> Collision:
    """Why the flown trajectory touched a surface (see :class:`Collision`)."""
    p = np.asarray(fp.collision_point, dtype=np.float64)
    traj = rec.trajectory
    # The polynomial and the sim's Hermite curve, densely (1 mm at 0.5 m/s).
    tt = np.linspace(0.0, traj.duration, max(200, int(traj.duration * 500)))
    poly = traj.sample(tt).position
    herm = _hermite(np.asarray(states.t) - states.t[0], np.asarray(states.position),
                    np.asarray(states.velocity), tt)
    dist = scene.distance
    poly_min = float(dist.distance(poly).min())
    herm_min = float(dist.distance(herm).min())
    q, face = nearest_surface(scene, p)
    obj_id = int(scene.face_object[face])
    obj = scene.object_by_id(obj_id).name if obj_id >= 0 else "none"
    start_dist = float(np.linalg.norm(p[:2] - start[:2]))
    exempt = start_dist <= planner_mod.START_CLEARANCE_M
    p_rc = grid.world_to_cell(p[:2])
    q_rc = grid.world_to_cell(q[:2])
    # States of the cells the body disk (radius) overlaps.
    res = grid.resolution
    r_cells = int(math.ceil(radius / res)) + 1
    disk: dict[str, int] = {}
    for di in range(-r_cells, r_cells + 1):
        for dj in range(-r_cells, r_cells + 1):
            rc = p_rc + np.array([di, dj])
            lo = grid.origin + rc[::-1] * res
            gap = np.maximum(np.maximum(lo - p[:2], 0.0), p[:2] - (lo + res))
            if np.hypot(*gap) < radius:
                s = _cell_state(grid, rc)
                disk[s] = disk.get(s, 0) + 1
    s_state = _cell_state(grid, q_rc)
    hits = passes = 0
    if grid.inside(q_rc):
        hits = int(observed.hits[q_rc[0], q_rc[1]])
        passes = int(observed.passes[q_rc[0], q_rc[1]])
    gap_nonfree = _gap_to_mask(grid, p[:2], ~grid.free)
    gap_occ = _gap_to_mask(grid, p[:2], grid.occupied)
    surf_gap = _gap_to_mask(grid, q[:2], ~grid.free)
    check = _first_bad_sample(traj, grid)
    in_band = abs(q[2] - cfg.flight_height) <= cfg.band
    p_state = _cell_state(grid, p_rc)
    if exempt and p_state != "traversable":
        cause = "start-clearance exemption"
    elif s_state == "unknown":
        cause = "surface in an unknown cell next to the path"
    elif s_state in ("free-inflated", "traversable"):
        if hits > 0:
            cause = "surface cell marked free by the occupied_ratio rule"
        else:
            cause = "surface cell marked free: never hit, only passed"
    elif s_state == "occupied":
        cause = "surface cell occupied: inflation too small / diagonal"
    else:
        cause = f"surface cell {s_state}"
    letters = {"traversable": "T", "free-inflated": "f", "occupied": "O", "unknown": "?",
               "outside": " "}
    patch: dict[str, Any] = {"origin_cell": (q_rc - 2).tolist(), "state": [], "hits": [],
                             "passes": []}
    for di in range(-2, 3):
        row_s, row_h, row_p = "", [], []
        for dj in range(-2, 3):
            rc = q_rc + np.array([di, dj])
            row_s += letters[_cell_state(grid, rc)]
            inside = bool(grid.inside(rc))
            row_h.append(int(observed.hits[rc[0], rc[1]]) if inside else -1)
            row_p.append(int(observed.passes[rc[0], rc[1]]) if inside else -1)
        patch["state"].append(row_s)
        patch["hits"].append(row_h)
        patch["passes"].append(row_p)
    return Collision(
        scene="",
        planner=planner,
        iteration=iteration,
        t=float(fp.collision_t),
        point=np.round(p, 3).tolist(),
        start=np.round(start, 3).tolist(),
        goal=np.round(rec.chosen_candidate.goal, 3).tolist(),
        start_dist_xy=round(start_dist, 3),
        exempt_by_start_clearance=bool(exempt),
        surface_point=np.round(q, 3).tolist(),
        surface_z_in_band=bool(in_band),
        surface_object=obj,
        poly_min_dist=round(poly_min, 4),
        hermite_min_dist=round(herm_min, 4),
        poly_collides=bool(poly_min < radius),
        point_cell_state=p_state,
        surface_cell_state=s_state,
        surface_cell_hits=hits,
        surface_cell_passes=passes,
        body_disk_states=disk,
        gap_to_nonfree_cell=round(gap_nonfree, 3),
        gap_to_occupied_cell=round(gap_occ, 3),
        surface_gap_to_nonfree_cell=round(surf_gap, 3),
        check_without_exemption=None if check is None else np.round(check, 3).tolist(),
        cause=cause,
        waypoints=np.round(rec.chosen_candidate.waypoints[:, :2], 3).tolist(),
        patch=patch,
    )


def source_fingerprint() -> dict[str, str]:
    """Short sha1 of the planner / sim modules in use (others edit them while we run)."""
    import hashlib

    import ap_planner.grid as grid_mod
    import ap_sim.flight as flight_mod

    out = {}
    for m in (baselines_mod, planner_mod, grid_mod, flight_mod):
        path = Path(m.__file__)
        out[m.__name__] = f"{path} {hashlib.sha1(path.read_bytes()).hexdigest()[:10]}"
    return out


# ---------------------------------------------------------------------------- exploration


class CoreExplorer:
    """The sim and a baseline planner, frame by frame, as the two nodes run them."""

    def __init__(
        self,
        scene_spec: str,
        planner: str,
        *,
        profile: str = "default",
        apartment: ApartmentConfig | None = None,
        seed: int = 0,
        max_iterations: int | None = None,
        verbose: bool = False,
    ) -> None:
        prof = load_profile(profile)
        spec = str(scene_spec)
        self.scene_name = spec + (
            f"@{apartment.width:g}x{apartment.depth:g}" if apartment else ""
        )
        # Digits: a generator seed (with the apartment size); anything else goes to
        # load_scene as it is (a scene family spec, a Replica directory, a mesh file).
        self.scene = load_scene(spec, config=apartment) if spec.isdigit() else load_scene(spec)
        sim_kw = {k: v for k, v in prof["sim"].items() if k in _fields(SimConfig)}
        self.sim = SimConfig(**sim_kw)
        plan_kw = {k: v for k, v in prof["planner"].items() if k in _fields(PlannerConfig)}
        plan_kw.update(planner=planner, seed=seed)
        if max_iterations is not None:
            plan_kw["max_iterations"] = max_iterations
        self.cfg = PlannerConfig(**plan_kw)
        self.flight = FlightConfig(
            camera_rate_hz=self.sim.camera_rate_hz,
            gimbal=self.sim.gimbal,
            collision_radius=self.sim.collision_radius,
            start_tolerance=self.sim.start_tolerance,
        )
        self.K = intrinsics_from_hfov(self.sim.width, self.sim.height,
                                      np.deg2rad(self.sim.hfov_deg))
        self.camera = RaycastCamera(self.scene, self.sim.width, self.sim.height, self.K)
        if self.sim.spawn:
            self.position = np.asarray(self.sim.spawn[:3], float)
            self.yaw = float(self.sim.spawn[3])
        else:
            clearance = min(self.sim.collision_radius + 0.25, 0.5)
            self.position = default_spawn(self.scene, self.sim.flight_height, clearance)
            self.yaw = 0.0
        mapper = prof["mapper"]
        geometry = mapper_slice_geometry(
            self.scene, float(mapper.get("voxel_size", 0.2)),
            float(mapper.get("flight_height", self.cfg.flight_height)),
        )
        self.observed = ObservedGrid.like(geometry, self.cfg.flight_height, self.cfg.baseline())
        self.planner = BaselinePlanner(planner, self.observed, self.cfg)
        self.verbose = verbose
        self.result = RunResult(self.scene_name, planner, "")

    def _fly(self, fp: FlightPlan) -> None:
        for T in fp.T_world_cam:
            frame = self.camera.render(T)
            self.observed.integrate(frame.depth, self.K, T)
        if len(fp):
            self.position = fp.position[-1].copy()
            self.yaw = body_yaw(fp.R_body[-1])
            self.result.distance += float(fp.distance[-1])

    def _clearance(self, states, fp: FlightPlan) -> float:
        t = np.asarray(states.t) - states.t[0]
        end = fp.collision_t if fp.collided else float(t[-1])
        pos = np.asarray(states.position)
        length = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
        tq = np.linspace(0.0, end, max(2, int(length / 0.01) + 2))
        p = _hermite(t, pos, np.asarray(states.velocity), tq)
        return float(self.scene.distance.distance(p).min())

    def spin(self) -> None:
        """The sim's initial turn (trajectory 0)."""
        if self.sim.spin_duration_s > 0:
            states = spin_states(self.position, self.yaw, self.sim.spin_duration_s)
            self._fly(plan_flight(states, self.scene, self.flight))

    def step(self) -> IterationLog | None:
        """One planning iteration and its flight; None once the planner stops."""
        start = self.position.copy()
        # The grid plan() builds, kept for the diagnosis (frames only arrive after planning).
        grid = baselines_mod.build_planning_grid(self.observed.to_grid_map(),
                                                 self.planner.grid_config)
        t0 = time.perf_counter()
        try:
            rec = self.planner.plan(start, self.yaw)
        except Exception as err:  # the node would die here (only PlannerError is caught)
            self.result.terminated = f"planner raised {type(err).__name__}: {err}"
            return None
        log = IterationLog(rec.iteration, rec.spin_only, rec.warning,
                           rec.trajectory.duration, False, plan_s=time.perf_counter() - t0)
        self.result.iterations.append(log)
        limit = self.cfg.max_iterations
        if rec.terminated or (limit > 0 and rec.iteration >= limit):
            reason = getattr(rec, "stop_reason", "") or "rule"
            self.result.terminated = reason if rec.terminated else f"max_iterations ({limit})"
            return None
        states = rec.trajectory.to_sampled_states(self.cfg.sample_rate)
        try:
            fp = plan_flight(states, self.scene, self.flight, start_position=start)
        except SimError as err:
            log.rejected = str(err)
            return log
        if not rec.spin_only:
            log.clearance = self._clearance(states, fp)
        if fp.collided:
            log.collided = True
            col = diagnose(self.scene, self.planner.mode, rec.iteration, grid, self.observed,
                           rec, states, fp, start, self.cfg, self.flight.collision_radius)
            col.scene = self.scene_name
            self.result.collisions.append(col)
            if self.verbose:
                print(f"  COLLISION it {rec.iteration} t={col.t:.2f} at {col.point}: "
                      f"{col.cause}", flush=True)
        self._fly(fp)
        if self.verbose:
            flag = "SPIN " if log.spin else ""
            print(f"  it {rec.iteration:3d} {flag}{log.duration:5.1f} s  plan {log.plan_s:.2f} s"
                  f"  pos {np.round(self.position, 2).tolist()}  {log.warning[:110]}",
                  flush=True)
        return log

    def run(self) -> RunResult:
        """Spin, then plan and fly until the planner stops."""
        t0 = time.perf_counter()
        self.spin()
        while self.step() is not None:
            pass
        self.result.wall_s = time.perf_counter() - t0
        self.result.coverage = self.coverage()
        self.result.sources = source_fingerprint()
        return self.result

    def coverage(self) -> float:
        """See :attr:`RunResult.coverage`."""
        fs = self.scene.free_space(self.cfg.flight_height, 0.05, self.flight.collision_radius)
        xy = fs.cell_centers()[fs.free][:, :2]
        if len(xy) == 0:
            return math.nan
        obs = self.observed
        col = np.floor((xy[:, 0] - obs.origin[0]) / obs.resolution).astype(int)
        row = np.floor((xy[:, 1] - obs.origin[1]) / obs.resolution).astype(int)
        ok = (row >= 0) & (row < obs.shape[0]) & (col >= 0) & (col < obs.shape[1])
        occ = obs.occupancy()
        known = np.zeros(len(xy), bool)
        known[ok] = occ[row[ok], col[ok]] == 0
        return float(known.mean())


# ---------------------------------------------------------------------------- fixes


_ORIGINAL = {
    "build_planning_grid": baselines_mod.build_planning_grid,
    "frontier_mask": baselines_mod.frontier_mask,
    "frontier_clusters": baselines_mod.frontier_clusters,
}


def unknown_margin_grid(structure: np.ndarray):
    """A copy of ``build_planning_grid`` that also keeps cells next to unknown space out.

    Traversable = known free, clear of the dilated occupied cells (unchanged) **and** not
    within ``structure`` of an unknown cell. With a 3x3 square every point of a traversable
    cell is at least one cell (0.2 m) from unknown space, more than the body radius, so an
    unseen surface in unknown space (or reaching just past its boundary into a cell seen free)
    cannot be touched by a trajectory whose samples stay in traversable cells.
    """

    def build(grid, config=None):
        pg = _ORIGINAL["build_planning_grid"](grid, config)
        if not pg.unknown.any():
            return pg
        near_unknown = ndimage.binary_dilation(pg.unknown, structure=structure)
        return dataclasses.replace(pg, traversable=pg.traversable & ~near_unknown)

    return build


def frontier_clusters_setback(reach: int = 2):
    """``frontier_clusters`` whose kept clusters are grown by ``reach`` cells (Chebyshev).

    The frontier cells touch unknown space, so with a margin around unknown space they are
    never traversable; ``BaselinePlanner.plan`` intersects the reachable traversable cells
    with ``labels > 0``, so growing the labels makes the goal the nearest traversable cell
    within ``reach`` cells of a frontier (which stays in view from there). Small clusters
    are dropped before growing, as before.
    """

    def clusters(mask, min_cells=1):
        labels, n = _ORIGINAL["frontier_clusters"](mask, min_cells)
        if n == 0:
            return labels, n
        grown = ndimage.grey_dilation(labels, footprint=np.ones((2 * reach + 1,) * 2, bool))
        return np.where(labels > 0, labels, grown).astype(np.int32), n

    return clusters


def frontier_mask_setback(reach: int = 2):
    """Frontier goals one step back: known-free cells within ``reach`` cells of a frontier.

    The frontier cells themselves touch unknown space, so with the unknown margin they are
    never traversable; the goal becomes the nearest traversable cell next to the frontier
    (the frontier stays in view from there).
    """

    def mask(data):
        f = _ORIGINAL["frontier_mask"](data)
        near = ndimage.binary_dilation(f, structure=np.ones((2 * reach + 1,) * 2, bool))
        return near & (np.asarray(data) == 0)

    return mask


def untraversable_times_prefix(traj, grid, start_xy, clearance):
    """Copy of ``ap_planner.planner.untraversable_times`` with a narrower start exemption.

    The original exempts *every* sample within ``clearance`` (0.6 m) of the start, so a
    min-snap curve that bulges backwards from a body at rest (seen: 0.47 m into a wall from
    a start 0.41 m from it) passes the check. Here only the leading run of samples before the
    first traversable one is exempt (the body leaving the inflation margin it stopped in),
    and only in known-free cells or the start's own cell.
    """
    duration = traj.path_duration
    if duration <= 0:
        return np.zeros(0)
    peak = max(float(np.abs(traj.sample(np.linspace(0, duration, 50)).velocity).max()), 1e-3)
    n = int(np.ceil(duration * peak / 0.02)) + 2
    t = np.linspace(0.0, duration, n)
    xy = traj.sample(t).position[:, :2]
    rc = grid.world_to_cell(xy)
    inside = grid.inside(rc)
    ok = np.zeros(len(xy), dtype=bool)
    ok[inside] = grid.traversable[rc[inside, 0], rc[inside, 1]]
    lead = np.zeros(len(xy), dtype=bool)
    lead[: int(np.argmax(ok)) if ok.any() else len(ok)] = True
    free = np.zeros(len(xy), dtype=bool)
    free[inside] = grid.free[rc[inside, 0], rc[inside, 1]]
    start_cell = grid.world_to_cell(np.asarray(start_xy, dtype=np.float64)[:2])
    free |= np.all(rc == start_cell[None, :], axis=1)
    near = np.linalg.norm(xy - np.asarray(start_xy, dtype=np.float64)[:2], axis=1) <= clearance
    ok |= lead & near & free
    return t[~ok]


def frequency_distribution_floored(counts, beta):
    """``frequency_distribution`` with its probabilities floored at the smallest normal float.

    ``BaselinePlanner.plan`` draws the whole goal order with ``rng.choice(G, size=G,
    replace=False, p=probs)``, which raises ``ValueError: Fewer non-zero entries in p than
    size`` once ``exp(-beta (c_i - c_min))`` underflows to 0 (a seen-count gap above ~745,
    reached after a few dozen iterations, or after 6 in the open-plan ``loft``). In the node
    that ValueError is not caught (only PlannerError is) and kills the planner. The floor
    changes nothing where no probability underflows.
    """
    p = _ORIGINAL["frequency_distribution"](counts, beta)
    return np.maximum(p, np.finfo(np.float64).tiny)


_ORIGINAL["frequency_distribution"] = baselines_mod.frequency_distribution

FIXES: dict[str, Callable[[], None]] = {}


def _fix(name: str):
    def deco(fn):
        FIXES[name] = fn
        return fn
    return deco


@_fix("none")
def _no_fix() -> None:
    pass


@_fix("unknown-margin")
def _fix_unknown_margin() -> None:
    """Cells touching unknown space (8-neighbourhood) are not traversable; frontier goals are
    the traversable cells within two cells of a frontier."""
    baselines_mod.build_planning_grid = unknown_margin_grid(np.ones((3, 3), bool))
    planner_mod.build_planning_grid = baselines_mod.build_planning_grid
    baselines_mod.frontier_mask = frontier_mask_setback(2)


@_fix("nonfree-margin")
def _fix_nonfree_margin() -> None:
    """Cells with any unknown or occupied 8-neighbour are not traversable (on top of the
    occupied dilation); frontier goals set back as in ``unknown-margin``."""

    def build(grid, config=None):
        pg = _ORIGINAL["build_planning_grid"](grid, config)
        near = ndimage.binary_dilation(~pg.free, structure=np.ones((3, 3), bool))
        return dataclasses.replace(pg, traversable=pg.traversable & ~near)

    baselines_mod.build_planning_grid = build
    planner_mod.build_planning_grid = build
    baselines_mod.frontier_mask = frontier_mask_setback(2)


@_fix("start-prefix")
def _fix_start_prefix() -> None:
    """Only the start exemption narrowed (see :func:`untraversable_times_prefix`)."""
    planner_mod.untraversable_times = untraversable_times_prefix


@_fix("recommended")
def _fix_recommended() -> None:
    """Known-free 8-neighbourhood for traversable cells, frontier clusters grown by two cells
    (cluster, then grow), the narrower start exemption."""
    _fix_nonfree_margin()
    baselines_mod.frontier_mask = _ORIGINAL["frontier_mask"]
    baselines_mod.frontier_clusters = frontier_clusters_setback(2)
    _fix_start_prefix()


@_fix("recommended-wide")
def _fix_recommended_wide() -> None:
    """``recommended`` with two cells (5x5) of margin around unknown space (one around
    occupied), frontier clusters grown by three cells."""

    def build(grid, config=None):
        pg = _ORIGINAL["build_planning_grid"](grid, config)
        near = ndimage.binary_dilation(~pg.free, structure=np.ones((3, 3), bool))
        if pg.unknown.any():
            near |= ndimage.binary_dilation(pg.unknown, structure=np.ones((5, 5), bool))
        return dataclasses.replace(pg, traversable=pg.traversable & ~near)

    baselines_mod.build_planning_grid = build
    planner_mod.build_planning_grid = build
    baselines_mod.frontier_clusters = frontier_clusters_setback(3)
    _fix_start_prefix()


@_fix("unknown-margin4")
def _fix_unknown_margin4() -> None:
    """Unknown margin over the 4-neighbourhood only (diagonal cells stay traversable)."""
    baselines_mod.build_planning_grid = unknown_margin_grid(
        ndimage.generate_binary_structure(2, 1)
    )
    planner_mod.build_planning_grid = baselines_mod.build_planning_grid
    baselines_mod.frontier_mask = frontier_mask_setback(2)


# ---------------------------------------------------------------------------- CLI


def summarize(results: list[RunResult]) -> str:
    """Per-run table, collision causes and stall statistics."""
    lines = ["scene        planner    fix                 iters  coll  spins  runs(len)"
             "          dist m  cover  wall s  stop"]
    causes: dict[str, int] = {}
    warns: dict[str, int] = {}
    for r in results:
        runs = r.spin_runs()
        n_spin = sum(it.spin for it in r.iterations)
        lines.append(
            f"{r.scene:12s} {r.planner:10s} {r.fix:18s} {len(r.iterations):5d} "
            f"{len(r.collisions):5d} {n_spin:6d}  {str(runs)[:18]:18s} {r.distance:7.1f} "
            f"{r.coverage:6.3f} {r.wall_s:7.1f}  {r.terminated}"
        )
        for c in r.collisions:
            causes[c.cause] = causes.get(c.cause, 0) + 1
        for it in r.iterations:
            if it.warning:
                key = _warning_kind(it.warning)
                warns[key] = warns.get(key, 0) + 1
    lines.append("collision causes: " + json.dumps(causes))
    cl = np.array([it.clearance for r in results for it in r.iterations
                   if math.isfinite(it.clearance)])
    if len(cl):
        lines.append(
            f"flown-path clearance to the mesh over {len(cl)} trajectories: min {cl.min():.3f}"
            f" m, 1% {np.percentile(cl, 1):.3f}, 5% {np.percentile(cl, 5):.3f}, median "
            f"{np.median(cl):.3f}; below 0.15 m: {int((cl < 0.15).sum())}, below 0.18 m: "
            f"{int((cl < 0.18).sum())}"
        )
    lines.append("warnings: " + json.dumps(warns))
    return "\n".join(lines)


def _warning_kind(text: str) -> str:
    for key in ("no reachable unvisited frontier", "not accurate", "leaves known free space",
                "no path from the body", "no known free cell", "every goal failed",
                "goal(s) failed first"):
        if key in text:
            prefix = "spin: " if text.startswith("spinning") else ""
            return prefix + key
    return text[:60]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="+", default=["0", "1", "2"],
                    help="generator seeds (digits) or load_scene specs")
    ap.add_argument("--planners", nargs="+", default=["frontier", "frequency"])
    ap.add_argument("--iterations", type=int, default=40, help="max_iterations (node rule)")
    ap.add_argument("--size", default="", help="apartment WxD in metres, e.g. 8x12 (seeds)")
    ap.add_argument("--profile", default="default")
    ap.add_argument("--seed", type=int, default=0, help="planner seed")
    ap.add_argument("--fix", default="none", choices=sorted(FIXES))
    ap.add_argument("--json", default="", help="write all records here")
    ap.add_argument("--frequency-crash", action="store_true",
                    help="keep the frequency goal draw's ValueError (default: floored)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    apartment = None
    if args.size:
        w, d = (float(v) for v in args.size.lower().split("x"))
        apartment = ApartmentConfig(width=w, depth=d)
    FIXES[args.fix]()
    if not args.frequency_crash:
        baselines_mod.frequency_distribution = frequency_distribution_floored
    results = []
    for s in args.scenes:
        for p in args.planners:
            print(f"== scene {s} {args.size} planner {p} fix {args.fix}", flush=True)
            ex = CoreExplorer(s, p, profile=args.profile, apartment=apartment, seed=args.seed,
                              max_iterations=args.iterations, verbose=args.verbose)
            ex.result.fix = args.fix
            r = ex.run()
            results.append(r)
            for c in r.collisions:
                print("  " + json.dumps(dataclasses.asdict(c)), flush=True)
            print(summarize([r]).splitlines()[1], flush=True)
    print(summarize(results))
    if args.json:
        Path(args.json).write_text(json.dumps([dataclasses.asdict(r) for r in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
