"""Frontier / frequency exploration from the pure cores, without ROS: collisions and stalls.

Reproduces what the ``ap_sim`` and ``ap_planner`` nodes do for a baseline planner, frame by
frame, in one process:

* the scene (``load_scene(seed, ApartmentConfig)``), the spawn of ``ap_sim.node`` (free cell
  nearest the centre of the largest room with ``collision_radius + 0.25`` m clearance, yaw 0),
  the 160x120, 90 degree camera, the flight of ``plan_flight`` at the profile's camera rate
  with its collision sweep, the initial ``spin_states`` turn;
* the planner's ``ObservedSlice`` with the geometry of the mapper's occupancy slice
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
    .venv/bin/python benchmarks/core_explore.py --scenes office:0 ring:0 --margin-cells 2

``--scenes`` takes generator seeds (``--size WxD`` sets the apartment) or any ``load_scene``
spec (``office:0``, ``loft:0``, ``ring:0``, a mesh). ``--margin-cells N`` overrides the
planning grid's margin around space not known free (``GridConfig.margin_cells``; 0 restores
the design that collided, see docs/design-notes.md). ``--json PATH`` writes
every record; ``-v`` prints every iteration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from trimesh.triangles import closest_point

import ap_planner.baselines as baselines_mod
import ap_planner.planner as planner_mod
from ap_msgs_py.occupancy import GridMap
from ap_planner.baselines import BaselinePlanner, ObservedSlice
from ap_planner.config import PlannerConfig, flatten_parameters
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
    profile = {k: dict(data.get(k) or {}) for k in ("sim", "mapper", "planner", "run")}
    for section in ("sim", "mapper", "planner"):  # common: set once, for every node
        profile[section].update(data.get("common") or {})
    return profile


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
    variant: str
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
    observed: ObservedSlice,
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
    in_band = abs(q[2] - cfg.flight_height) <= cfg.baseline.band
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
        margin_cells: int | None = None,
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
        plan_kw = flatten_parameters(prof["planner"])
        plan_kw.update(planner=planner, seed=seed)
        if max_iterations is not None:
            plan_kw["max_iterations"] = max_iterations
        if margin_cells is not None:
            plan_kw["grid.margin_cells"] = margin_cells
        self.cfg = PlannerConfig.from_dict(plan_kw)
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
        self.observed = ObservedSlice.like(geometry, self.cfg.flight_height, self.cfg.baseline)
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


def summarize(results: list[RunResult]) -> str:
    """Per-run table, collision causes and stall statistics."""
    lines = ["scene        planner    variant             iters  coll  spins  runs(len)"
             "          dist m  cover  wall s  stop"]
    causes: dict[str, int] = {}
    warns: dict[str, int] = {}
    for r in results:
        runs = r.spin_runs()
        n_spin = sum(it.spin for it in r.iterations)
        lines.append(
            f"{r.scene:12s} {r.planner:10s} {r.variant:18s} {len(r.iterations):5d} "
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
    ap.add_argument("--margin-cells", type=int, default=None,
                    help="planning-grid margin around space not known free (default: config)")
    ap.add_argument("--json", default="", help="write all records here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    apartment = None
    if args.size:
        w, d = (float(v) for v in args.size.lower().split("x"))
        apartment = ApartmentConfig(width=w, depth=d)
    variant = "default" if args.margin_cells is None else f"margin {args.margin_cells}"
    results = []
    for s in args.scenes:
        for p in args.planners:
            print(f"== scene {s} {args.size} planner {p} {variant}", flush=True)
            ex = CoreExplorer(s, p, profile=args.profile, apartment=apartment, seed=args.seed,
                              max_iterations=args.iterations, verbose=args.verbose,
                              margin_cells=args.margin_cells)
            ex.result.variant = variant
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
