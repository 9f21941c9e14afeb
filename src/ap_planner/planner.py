"""One predictive-information planning iteration, as small pure pieces.

``propose`` samples N goals over the known free cells reachable from the body (uniformly,
as the paper, or ``mixed``: part of them near unknown space, all away from earlier goals),
plans a path to each (Dijkstra + shortcut), allocates time (trapezoid), solves the min-snap
trajectory with the ballerina yaw, and samples M camera poses along it (goal spin included).
The entropies of those views come from outside (the ROS node asks the mapper; tests pass a
fake): ``choose`` scores (information, optionally discounted by the path length) and picks,
``plan`` does both with a synchronous :class:`EntropySource`. Without any reachable goal the
proposal is a spin in place, flagged with a warning, never an exception; a planner that makes
no progress ends as stuck (:mod:`ap_planner.progress`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from ap_msgs_py.camera import yaw_optical_poses

from .config import (
    GridConfig,
    InformationConfig,
    MinSnapConfig,
    PlannerConfig,
    SamplingConfig,
    TimingConfig,
    YawConfig,
)
from .errors import PlannerError
from .grid import GridLike, PlanningGrid, ShortestPaths, build_planning_grid, plan_path
from .grid import shortest_paths as dijkstra_paths
from .information import (
    MODALITIES,
    Termination,
    ViewEntropies,
    score_candidates,
    view_totals,
)
from .minsnap import Trajectory, solve_min_snap
from .progress import ProgressGuard
from .timing import segment_times
from .yaw import ballerina_yaw

__all__ = [
    "Candidate",
    "CandidateSet",
    "EntropySource",
    "IterationRecord",
    "PIPlanner",
    "TrajectoryBuilder",
    "camera_poses",
    "path_poses",
    "sample_views",
]


def camera_poses(position: npt.ArrayLike, yaw: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(N, 4, 4) T_world_cam of a gimbal-levelled camera at the body, looking along the heading.

    Optical frame: z forward = (cos yaw, sin yaw, 0), x right = (sin yaw, -cos yaw, 0),
    y down = (0, 0, -1) (``ap_msgs_py.camera.yaw_optical_poses``).

    Args:
        position: (N, 3) m.
        yaw: (N,) rad.
    """
    return yaw_optical_poses(position, yaw)


def path_poses(waypoints: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(L, 4, 4) body poses at (L, 3) waypoints, heading along the next segment (yaw only).

    The last waypoint keeps the heading of the segment before it.
    """
    wp = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
    d = np.diff(wp[:, :2], axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
    yaw = np.concatenate([yaw, yaw[-1:] if len(yaw) else [0.0]])
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.tile(np.eye(4), (len(wp), 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, :3, 3] = wp
    return T


def sample_views(
    trajectory: Trajectory, n_views: int, spin_views: int = 0
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """M camera poses along the trajectory, sorted by time.

    ``spin_views`` 0: at equal time steps ``(k + 1) / M * duration`` over the whole
    trajectory, the last at its end (the paper). ``spin_views`` S > 0: S of the M views at
    the goal spin, where the yaw has turned ``j / S`` of it (j = 1..S: with S = 4 and a 90
    degree camera they see all around the goal), and the other M - S at the midpoints of M - S
    equal steps of the path's time. A trajectory without a spin has all M along its path;
    a spin in place has all M in its spin.

    Returns:
        (M,) times, s, and (M, 4, 4) T_world_cam.
    """
    total, path_t = trajectory.duration, trajectory.path_duration
    spin_t = total - path_t
    s = min(int(spin_views), n_views) if spin_t > 1e-9 else 0
    if s and path_t <= 1e-9:
        s = n_views
    if s == 0:
        t = (np.arange(1, n_views + 1) / n_views) * total
    else:
        p = n_views - s
        t_path = path_t * (np.arange(p) + 0.5) / max(p, 1)
        tt = np.linspace(path_t, total, 257)
        yaw = np.unwrap(trajectory.sample(tt).yaw)
        turned = np.maximum.accumulate(np.abs(yaw - yaw[0]))
        t_spin = np.interp(turned[-1] * np.arange(1, s + 1) / s, turned, tt)
        t_spin[-1] = total
        t = np.concatenate([t_path, t_spin])
    st = trajectory.sample(t)
    return t, camera_poses(st.position, st.yaw)


YAW_MARGIN = 1.5
"""A path turning ``turns_along_path`` full turns lasts at least this many times the turn at
the yaw-rate limit (a min-snap yaw profile peaks above its mean rate)."""


def stretch_for_yaw(
    times: npt.NDArray[np.float64], yaw: YawConfig, timing: TimingConfig
) -> npt.NDArray[np.float64]:
    """Lengthen short paths so the ballerina turn along them fits the yaw-rate limit.

    Without this, a 0.2 m path with a full turn along it gets a yaw rate of several rad/s,
    and the uniform slow-down that enforces the limits afterwards stretches the whole
    trajectory (goal spin included) to minutes.
    """
    turn = 2.0 * math.pi * abs(yaw.turns_along_path)
    need = YAW_MARGIN * turn / timing.yaw_rate if turn > 0 else 0.0
    total = float(np.sum(times))
    if total <= 0 or total >= need:
        return times
    return times * (need / total)


def split_long_segments(
    waypoints: npt.NDArray[np.float64], max_length: float
) -> npt.NDArray[np.float64]:
    """(L', 3) waypoints with every segment longer than ``max_length`` split into equal pieces.

    The waypoints themselves are kept, so the path is the same polyline; ``max_length`` 0
    returns them unchanged.
    """
    if max_length <= 0 or len(waypoints) < 2:
        return waypoints
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    pieces = np.maximum(1, np.ceil(seg / max_length - 1e-9).astype(np.int64))
    if np.all(pieces == 1):
        return waypoints
    out = [waypoints[:1]]
    for a, b, k in zip(waypoints[:-1], waypoints[1:], pieces, strict=True):
        f = np.arange(1, k + 1, dtype=np.float64)[:, None] / k
        out.append(a + f * (b - a))
    return np.concatenate(out, axis=0)


@dataclass(frozen=True)
class TrajectoryBuilder:
    """Waypoints -> time allocation -> min-snap with ballerina yaw (-> limit-respecting time)."""

    timing: TimingConfig = field(default_factory=TimingConfig)
    """Speed profile and limits."""
    yaw: YawConfig = field(default_factory=YawConfig)
    """Ballerina yaw."""
    solver: MinSnapConfig = field(default_factory=MinSnapConfig)
    """Min-snap solver settings (direct KKT solve, OSQP fallback, physical tolerances)."""

    def build(self, waypoints: npt.ArrayLike, yaw0: float) -> Trajectory:
        """Trajectory through (L, 3) waypoints (L = 1: spin in place) starting at yaw0 (rad).

        Raises:
            PlannerError: the QP failed (see :func:`solve_min_snap`).
        """
        wp = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        if len(wp) >= 2:
            keep = np.concatenate([[True], np.linalg.norm(np.diff(wp, axis=0), axis=1) > 1e-6])
            wp = wp[keep]
        if len(wp) == 1:
            plan = ballerina_yaw(np.empty(0), yaw0, self.yaw, self.timing)
            if plan.n_spin == 0:
                raise PlannerError("a spin in place needs turns_at_goal > 0")
            traj = solve_min_snap(wp, None, plan.waypoints, plan.times, self.solver)
        else:
            wp = split_long_segments(wp, self.timing.max_segment_length)
            times = stretch_for_yaw(segment_times(wp, self.timing), self.yaw, self.timing)
            plan = ballerina_yaw(times, yaw0, self.yaw, self.timing)
            traj = solve_min_snap(wp, times, plan.waypoints, plan.times, self.solver)
        if self.timing.respect_limits:
            traj = self._respect_limits(traj)
        return traj

    def _respect_limits(self, traj: Trajectory) -> Trajectory:
        """Uniformly slow down until speed, acceleration, yaw rate and yaw acceleration fit.

        Time scaling by k divides rates by k and accelerations by k^2, and the scaled
        trajectory is the min-snap one for the scaled segment times.
        """
        t = np.linspace(0.0, traj.duration, max(50, int(traj.duration * 100)))
        st = traj.sample(t)
        tm = self.timing
        v = float(np.linalg.norm(st.velocity, axis=1).max())
        a = float(np.linalg.norm(st.acceleration, axis=1).max())
        yr = float(np.abs(st.yaw_rate).max())
        ya = float(np.abs(st.yaw_acceleration).max())
        a_lim = min(tm.acceleration, tm.deceleration)
        k = max(
            1.0,
            v / tm.cruise_speed,
            math.sqrt(a / a_lim),
            yr / tm.yaw_rate,
            math.sqrt(ya / tm.yaw_acceleration),
        )
        return traj.scaled(k * (1.0 + 1e-6)) if k > 1.0 else traj


@dataclass(frozen=True)
class Candidate:
    """One candidate trajectory and the views it would give."""

    goal: npt.NDArray[np.float64]
    """(3,) goal position, m."""
    waypoints: npt.NDArray[np.float64]
    """(L, 3) shortcut path waypoints (start first), m."""
    trajectory: Trajectory
    """The min-snap trajectory (goal spin included)."""
    view_times: npt.NDArray[np.float64]
    """(M,) times of the views, s."""
    views: npt.NDArray[np.float64]
    """(M, 4, 4) T_world_cam of the views."""

    @property
    def length(self) -> float:
        """Length of the waypoint path, m (0 for a spin in place)."""
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())


@dataclass(frozen=True)
class CandidateSet:
    """What one iteration proposes."""

    candidates: tuple[Candidate, ...]
    """The candidates (at least one)."""
    start: npt.NDArray[np.float64]
    """(3,) body position at planning time, m."""
    start_yaw: float
    """Body yaw at planning time, rad."""
    spin_only: bool
    """No free reachable goal: the only candidate spins in place."""
    warning: str = ""
    """Why candidates are missing (empty if none is)."""
    reference: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4, 4)))
    """(R, 4, 4) already-flown views to score alongside (calibrates termination)."""
    stuck: bool = False
    """No progress is possible (see :mod:`ap_planner.progress`): the exploration ends."""

    def all_views(self) -> npt.NDArray[np.float64]:
        """(N * M, 4, 4) every view, candidate-major."""
        return np.concatenate([c.views for c in self.candidates], axis=0)


@dataclass(frozen=True)
class IterationRecord:
    """Everything one planning iteration decided."""

    iteration: int
    """Iteration number, from 1."""
    planner: str
    """``pi``, ``frontier`` or ``frequency``."""
    candidates: tuple[Candidate, ...]
    """The candidates."""
    scores: npt.NDArray[np.float64]
    """(N, 4) aggregated predictive information per modality (rgb, depth, semantic,
    occupancy), nats; nan where not scored (baselines, unscored fallback candidates)."""
    totals: npt.NDArray[np.float64]
    """(N,) the planner's score per candidate (pi: weighted information less its distance
    cost, or with ``per_second`` the information above the floor per second of flight;
    frontier: minus the path length; frequency: the goal's probability); nan where not
    scored."""
    chosen: int
    """Index of the chosen candidate (pi: the highest ``totals``)."""
    best_pi: float
    """pi: the largest undiscounted weighted information among the candidates, what the
    termination rule tests (nan for the baselines and unscored fallbacks)."""
    low_count: int
    """Consecutive low iterations after this one."""
    terminated: bool
    """Whether the termination rule has fired."""
    spin_only: bool = False
    """The plan is a spin in place (nothing free and reachable)."""
    fallback: bool = False
    """The choice is a fallback (render replies missing)."""
    warning: str = ""
    """Human-readable warning, empty when all went to plan."""
    reference_pi: float = float("nan")
    """Score of the already-flown reference views (nan when none were scored); the
    termination rule tests ``best_pi - reference_pi`` when it is finite."""
    stop_reason: str = ""
    """Why no more trajectories follow (``rule`` or ``stuck``, see
    :data:`ap_planner.progress.STOP_REASONS`); empty while exploring."""
    no_progress: int = 0
    """Iterations in a row without progress, this one included."""
    per_second: bool = False
    """``totals`` are nats per second of flight (``information.choice: rate``), not nats."""
    reference_scores: npt.NDArray[np.float64] = field(
        default_factory=lambda: np.full(len(MODALITIES), np.nan)
    )
    """(4,) per modality, the highest mean information of a reference group (the flown
    windows of :meth:`PIPlanner.reference_views`), nats; nan when none were scored. With
    ``scores.max(axis=0)`` it lets a run's termination be replayed per modality."""

    @property
    def chosen_candidate(self) -> Candidate:
        """The chosen candidate."""
        return self.candidates[self.chosen]

    @property
    def trajectory(self) -> Trajectory:
        """The chosen trajectory."""
        return self.candidates[self.chosen].trajectory

    def modality_scores(self) -> dict[str, float]:
        """Chosen candidate's information per modality name (for diagnostics)."""
        return {m: float(v) for m, v in zip(MODALITIES, self.scores[self.chosen], strict=True)}


class EntropySource(Protocol):
    """Synchronous source of per-view entropies (the node uses the asynchronous path)."""

    def __call__(self, T_world_cam: npt.NDArray[np.float64]) -> ViewEntropies:
        """(K, 4, 4) camera poses -> entropies of the K views."""
        ...


def spread_order(
    xy: npt.NDArray[np.float64], n: int, index: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """``index`` reordered so that its first ``n`` entries are spread over ``xy`` (G, 2).

    Greedy farthest-point order from the first entry (already random): each next pick is
    the point farthest from those picked, so every separate stretch of the boundary of
    known space gets a goal before any stretch gets two. The rest keep their order.
    """
    g = len(index)
    if g <= 1 or n <= 1:
        return index
    n = min(n, g)
    picked = np.zeros(g, dtype=bool)
    order = [0]
    picked[0] = True
    d2 = ((xy - xy[0]) ** 2).sum(axis=1)
    for _ in range(n - 1):
        d2[picked] = -1.0
        j = int(np.argmax(d2))
        order.append(j)
        picked[j] = True
        d2 = np.minimum(d2, ((xy - xy[j]) ** 2).sum(axis=1))
    return np.concatenate([index[order], index[~picked]])


def reachable_goal_cells(
    grid: PlanningGrid, paths: ShortestPaths, start_xy: npt.ArrayLike, min_distance: float = 0.0
) -> npt.NDArray[np.int64]:
    """(G, 2) traversable cells reachable from the start.

    The start cell and cells nearer than ``min_distance`` (straight line, m) are excluded.
    """
    mask = grid.traversable & paths.reachable
    mask[paths.start_cell] = False
    cells = np.argwhere(mask)
    if min_distance > 0 and len(cells):
        xy = grid.cell_to_world(cells)
        far = np.linalg.norm(xy - np.asarray(start_xy, dtype=np.float64)[:2], axis=1)
        cells = cells[far >= min_distance]
    return cells


def candidate_to_goal(
    builder: TrajectoryBuilder,
    grid: PlanningGrid,
    paths: ShortestPaths,
    start: npt.NDArray[np.float64],
    yaw0: float,
    goal_cell: tuple[int, int],
    flight_height: float,
    n_views: int,
    spin_views: int = 0,
) -> Candidate:
    """Path, trajectory and views (:func:`sample_views`) to one goal cell.

    Raises:
        PlannerError: unreachable goal or failed min-snap solve.
    """
    path = plan_path(grid, paths, start[:2], goal_cell)
    wp = np.empty((len(path.waypoints), 3))
    wp[:, :2] = path.waypoints
    wp[:, 2] = flight_height
    wp[0, 2] = start[2]
    # Split here rather than only in the builder, so the trajectory's segments are these
    # waypoints' and the refinement below splits the segments that left the free cells.
    wp = split_long_segments(wp, builder.timing.max_segment_length)
    # The min-snap curve bulges away from the waypoint polyline (most at doorway corners). A
    # trajectory that leaves the traversable cells gets the midpoint of each segment where it
    # does as an extra waypoint (midpoints lie on line-of-sight segments, so they are
    # traversable) and is solved again, which pulls it towards the polyline there; after
    # MAX_REFINE tries the goal is dropped. Only the offending segments are split, so the QP
    # stays small (splitting every segment grew it eightfold in three tries).
    for _ in range(MAX_REFINE + 1):
        traj = builder.build(wp, yaw0)
        bad_t = untraversable_times(traj, grid, start[:2], START_CLEARANCE_M)
        if len(bad_t) == 0:
            t, views = sample_views(traj, n_views, spin_views)
            return Candidate(wp[-1].copy(), wp, traj, t, views)
        breaks = traj.position.breaks
        seg = np.unique(np.clip(np.searchsorted(breaks, bad_t, side="right") - 1, 0,
                                len(wp) - 2))
        mid = 0.5 * (wp[seg] + wp[seg + 1])
        wp = np.insert(wp, seg + 1, mid, axis=0)
    bad = traj.sample(bad_t[:1]).position[0, :2]
    raise PlannerError(
        f"trajectory to {np.round(wp[-1, :2], 2).tolist()} leaves known free space near "
        f"{np.round(bad, 2).tolist()} even with {len(wp)} waypoints"
    )


MAX_REFINE = 3
"""Times a candidate's waypoints are densified before the goal is given up."""
START_CLEARANCE_M = 0.6
"""Samples this close to the start may lie in inflated cells (the body may start there)."""


def untraversable_times(
    traj: Trajectory, grid: PlanningGrid, start_xy: npt.ArrayLike, clearance: float
) -> npt.NDArray[np.float64]:
    """Times (s) of the sampled positions (every ~2 cm) outside the traversable cells.

    The leading samples before the first traversable one are exempt when they stay within
    ``clearance`` metres of ``start_xy`` and in known free cells (or the start's own cell):
    after a collision stop or a spin near a wall the body itself may sit in an inflated cell
    and must be able to leave it, but a curve that bulges back from the start into a wall
    is not exempt.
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
    lead = len(ok) if ok.all() else int(np.argmax(ok)) if ok.any() else len(ok)
    if lead and not ok[0]:
        start_cell = grid.world_to_cell(np.asarray(start_xy, dtype=np.float64)[:2])
        head = slice(0, lead)
        near = np.linalg.norm(xy[head] - np.asarray(start_xy, dtype=np.float64)[:2],
                              axis=1) <= clearance
        free = np.zeros(lead, dtype=bool)
        inside_h = inside[head]
        free[inside_h] = grid.free[rc[head][inside_h, 0], rc[head][inside_h, 1]]
        own = (rc[head] == start_cell).all(axis=1)
        ok[head] |= near & (free | own)
    return t[~ok]


def first_untraversable(
    traj: Trajectory, grid: PlanningGrid, start_xy: npt.ArrayLike, clearance: float
) -> npt.NDArray[np.float64] | None:
    """First sampled position (every ~2 cm) outside the traversable cells, or None.

    See :func:`untraversable_times` for the exemption near the start.
    """
    bad_t = untraversable_times(traj, grid, start_xy, clearance)
    if len(bad_t) == 0:
        return None
    return traj.sample(bad_t[:1]).position[0, :2]


def spin_candidate(
    builder: TrajectoryBuilder,
    start: npt.NDArray[np.float64],
    yaw0: float,
    n_views: int,
    spin_views: int = 0,
) -> Candidate:
    """A spin in place at the start (views: :func:`sample_views`)."""
    wp = np.asarray(start, dtype=np.float64).reshape(1, 3)
    traj = builder.build(wp, yaw0)
    t, views = sample_views(traj, n_views, spin_views)
    return Candidate(wp[0].copy(), wp, traj, t, views)


class PIPlanner:
    """Predictive-information planner: propose candidates, score their views, choose, stop."""

    def __init__(self, config: PlannerConfig | None = None, seed: int | None = None) -> None:
        """Build from the node's config; ``seed`` overrides ``config.seed``."""
        config = config or PlannerConfig()
        self.config = config
        self.grid_config: GridConfig = config.grid
        self.sampling: SamplingConfig = config.sampling
        self.information: InformationConfig = config.information
        self.builder = TrajectoryBuilder(config.timing, config.yaw, config.minsnap)
        self.rng = np.random.default_rng(config.seed if seed is None else seed)
        self.termination = Termination(
            self.information.threshold, self.information.patience,
            self.information.threshold_relative, int(self.information.window),
        )
        self.guard = ProgressGuard(config.progress)
        self.iteration = 0
        self.history: list[IterationRecord] = []
        self.flown_views: list[npt.NDArray[np.float64]] = []
        """Views of the trajectories chosen so far (each (M, 4, 4)): observed by now."""
        self.chosen_goals: list[npt.NDArray[np.float64]] = []
        """(3,) goals of the trajectories chosen so far, m."""
        self.floor = 0.0
        """Median weighted information of the last scored flown views (``aggregate:
        excess``), nats."""

    def reference_views(self) -> npt.NDArray[np.float64]:
        """(G * M, 4, 4) already-flown views: G pseudo-candidates of M = ``n_views`` views.

        Each group is a window of M consecutive views of the flown path (the views of the
        chosen trajectories in flight order), so it looks like a candidate trajectory's
        views; G = ``reference_views // n_views`` (at least 1). Scored like candidates and
        compared best against best (:meth:`choose`), the maximum over candidates no longer
        biases the excess upwards. With fewer than M flown views, all of them are one group.
        """
        n, m = self.information.reference_views, self.sampling.n_views
        if n == 0 or not self.flown_views:
            return np.zeros((0, 4, 4))
        flown = np.concatenate(self.flown_views, axis=0)
        if len(flown) <= m:
            return flown.copy()
        groups = max(1, n // m)
        starts = self.rng.integers(0, len(flown) - m + 1, size=groups)
        return np.concatenate([flown[s : s + m] for s in np.sort(starts)], axis=0)

    def reference_score(self, reference: ViewEntropies) -> tuple[float, np.ndarray]:
        """Score of the best reference group (see :meth:`reference_views`), nats.

        Also returns (4,) per modality the highest group mean.
        """
        m = self.sampling.n_views
        n = len(reference.marginal)
        groups = n // m if n >= m and n % m == 0 else 1
        scores = score_candidates(reference, groups, self.information, self.floor)
        return float(scores.total.max()), scores.per_modality.max(axis=0)

    def update_floor(self, reference: ViewEntropies | None) -> float:
        """The ``excess`` aggregation's floor, nats: median information of the flown views.

        Kept from the last round when this one scored no reference view; 0 before any.
        """
        if reference is not None and len(reference.marginal) > 0:
            self.floor = float(np.median(view_totals(reference, self.information)))
        return self.floor

    def propose(self, grid_map: GridLike, start: npt.ArrayLike, yaw0: float) -> CandidateSet:
        """Sample goals and build a candidate trajectory with views for each.

        Args:
            grid_map: occupancy slice at flight height.
            start: (3,) body position, m.
            yaw0: body yaw, rad.

        Returns:
            The candidates; a single spin in place with ``spin_only`` and a warning when no
            known free cell is reachable (or every solve failed).
        """
        start = np.asarray(start, dtype=np.float64).reshape(3)
        grid = build_planning_grid(grid_map, self.grid_config)
        it = self.iteration + 1
        self.guard.begin(it, start, int(np.count_nonzero(~grid.unknown)))
        n, m = self.sampling.n_candidates, self.sampling.n_views
        try:
            paths = dijkstra_paths(grid, start[:2], snap_radius=self._snap_radius(grid))
            cells = reachable_goal_cells(grid, paths, start, self.sampling.min_goal_distance)
        except PlannerError as err:
            return self._spin_set(start, yaw0, f"no path from the body: {err}")
        if len(cells):
            cells = cells[~self.guard.blocked(grid.cell_to_world(cells))]
        if len(cells) == 0:
            return self._spin_set(
                start, yaw0, "no known free cell reachable from the body (or all failed recently)"
            )
        # Failed goals are replaced by others: up to 2 N tries, every goal once when stalled.
        order = self._goal_order(grid, cells)
        if not self.guard.stalled:
            order = order[: 2 * n]
        candidates, errors = [], []
        for idx in order:
            if len(candidates) == n:
                break
            cell = (int(cells[idx, 0]), int(cells[idx, 1]))
            try:
                candidates.append(
                    candidate_to_goal(
                        self.builder, grid, paths, start, yaw0, cell,
                        self.config.flight_height, m, self.sampling.spin_views,
                    )
                )
            except PlannerError as err:
                errors.append(str(err))
                self.guard.goal_failed(grid.cell_to_world(cells[idx]), it, str(err))
        if not candidates:
            return self._spin_set(start, yaw0, f"every candidate failed: {errors[0]}")
        notes = [self.guard.stall_message()] if self.guard.stalled else []
        if errors:
            notes.append(f"{len(errors)} candidate(s) failed: {errors[0]}")
        if self.guard.hopeless:
            return self._spin_set(start, yaw0, "flying to every goal tried changed nothing")
        return CandidateSet(
            tuple(candidates), start, float(yaw0), False, "; ".join(notes),
            self.reference_views(),
        )

    def _goal_order(self, grid: PlanningGrid, cells: npt.NDArray[np.int64]) -> np.ndarray:
        """Indices into (G, 2) ``cells`` in the order goals are tried (first N are the sample).

        ``uniform``: a random permutation. ``mixed``: first ``boundary_fraction * N`` cells
        near unknown space (spread apart by farthest-point order with ``boundary_spread``,
        else in random order), then the others in random order, with cells near earlier
        goals last; every cell appears once (the tail serves retries and stalls).
        """
        perm = self.rng.permutation(len(cells))
        s = self.sampling
        if s.goal_sampling == "uniform":
            return perm
        xy = grid.cell_to_world(cells[perm])
        fresh = np.ones(len(perm), dtype=bool)
        if self.chosen_goals and s.revisit_radius > 0:
            past = np.asarray(self.chosen_goals)[:, :2]
            d2 = ((xy[:, None, :] - past[None, :, :]) ** 2).sum(-1).min(axis=1)
            fresh = d2 > s.revisit_radius**2
        near = np.zeros(len(perm), dtype=bool)
        if grid.unknown.any():
            to_unknown = ndimage.distance_transform_edt(~grid.unknown) * grid.resolution
            near = to_unknown[cells[perm, 0], cells[perm, 1]] <= s.boundary_distance
        n_boundary = int(round(s.boundary_fraction * s.n_candidates))
        boundary = np.flatnonzero(near & fresh)
        if s.boundary_spread:
            boundary = spread_order(xy[boundary], n_boundary, boundary)
        boundary = boundary[:n_boundary]
        rest = np.setdiff1d(np.flatnonzero(fresh), boundary, assume_unique=True)
        rest = rest[np.argsort(self.rng.random(len(rest)))]
        stale = np.flatnonzero(~fresh)
        return perm[np.concatenate([boundary, rest, stale]).astype(np.int64)]

    def choose(
        self,
        proposal: CandidateSet,
        entropies: ViewEntropies,
        reference: ViewEntropies | None = None,
    ) -> IterationRecord:
        """Score every candidate from its views' entropies, pick the best, update termination.

        Args:
            proposal: from :meth:`propose`.
            entropies: (N * M, 4) entropies of ``proposal.all_views()``, in order.
            reference: entropies of ``proposal.reference`` (None or empty: not scored). With
                them the termination rule tests the best score minus theirs. When the
                proposal has reference views but their entropies are missing (no reply), the
                excess is unknown and the rule is left as it was (neither counted nor reset),
                as in :meth:`fallback`.
        """
        self.update_floor(reference)
        scores = score_candidates(
            entropies, len(proposal.candidates), self.information, self.floor
        )
        best = float(scores.total[scores.best])
        totals, chosen, per_second = self._discounted(proposal, scores.total)
        ref, ref_mod = math.nan, np.full(len(MODALITIES), np.nan)
        if reference is not None and len(reference.marginal) > 0:
            ref, ref_mod = self.reference_score(reference)
        if math.isfinite(ref):
            terminated = self.termination.update(best - ref)
        elif len(proposal.reference):
            terminated = self.termination.terminated
        else:
            terminated = self.termination.update(best)
        return self._record(
            proposal,
            scores.per_modality,
            totals,
            chosen,
            best,
            proposal.warning,
            fallback=False,
            terminated=terminated,
            reference_pi=ref,
            reference_scores=ref_mod,
            per_second=per_second,
        )

    def _discounted(
        self, proposal: CandidateSet, total: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], int, bool]:
        """(N,) ``information * exp(-distance_discount * L) - distance_cost * L``, argmax.

        L is each candidate's path length, m. With ``choice: rate`` and some candidate above
        the floor: ``(information - floor) / duration`` (nats per second of flight) instead;
        the flag says which.
        """
        if self.information.choice == "rate" and self.floor > 0.0:
            # The gain above the floor in the aggregation's own terms: ``excess`` has taken
            # the floor off every view already, ``sum`` adds M views' worth of it.
            agg = self.information.aggregate
            floor = 0.0 if agg == "excess" else self.floor * (
                self.sampling.n_views if agg == "sum" else 1.0)
            gain = total - floor
            if float(np.max(gain)) > 0.0:
                durations = np.array([max(c.trajectory.duration, 1e-3)
                                      for c in proposal.candidates[: len(total)]])
                rate = gain / durations
                return rate, int(np.argmax(rate)), True
        lam, cost = self.information.distance_discount, self.information.distance_cost
        if lam > 0 or cost > 0:
            lengths = np.array([c.length for c in proposal.candidates[: len(total)]])
            total = total * np.exp(-lam * lengths) - cost * lengths
        return total, int(np.argmax(total)), False

    def fallback(
        self, proposal: CandidateSet, partial: Sequence[ViewEntropies], reason: str
    ) -> IterationRecord:
        """Choose without all replies.

        Picks the best of the first ``len(partial)`` candidates, or a random one when none
        was scored. Termination is left as it was (neither counted nor reset: the
        iteration's best is unknown).
        """
        n = len(proposal.candidates)
        per_mod = np.full((n, len(MODALITIES)), np.nan)
        totals = np.full(n, np.nan)
        if partial:
            k = len(partial)
            ent = ViewEntropies(
                np.concatenate([p.marginal for p in partial]),
                np.concatenate([p.conditional for p in partial]),
            )
            sc = score_candidates(ent, k, self.information, self.floor)
            per_mod[:k] = sc.per_modality
            totals[:k], chosen, per_second = self._discounted(proposal, sc.total)
            best = float(sc.total[sc.best])
            why = f"{reason}; chose the best of {k} scored candidate(s)"
        else:
            chosen, per_second = int(self.rng.integers(n)), False
            best = float("nan")
            why = f"{reason}; chose a random candidate"
        return self._record(
            proposal,
            per_mod,
            totals,
            chosen,
            best,
            why,
            fallback=True,
            terminated=self.termination.terminated,
            per_second=per_second,
        )

    def plan(
        self, grid_map: GridLike, start: npt.ArrayLike, yaw0: float, source: EntropySource
    ) -> IterationRecord:
        """One whole iteration with a synchronous entropy source."""
        proposal = self.propose(grid_map, start, yaw0)
        if proposal.spin_only:
            return self.spin_record(proposal)
        reference = source(proposal.reference) if len(proposal.reference) else None
        return self.choose(proposal, source(proposal.all_views()), reference)

    def spin_record(self, proposal: CandidateSet) -> IterationRecord:
        """Record of a spin-in-place iteration (no scoring; termination unchanged).

        A stuck proposal (no progress possible) terminates with ``stop_reason = "stuck"``.
        """
        n = len(proposal.candidates)
        return self._record(
            proposal,
            np.full((n, len(MODALITIES)), np.nan),
            np.full(n, np.nan),
            0,
            float("nan"),
            proposal.warning,
            fallback=False,
            terminated=self.termination.terminated or proposal.stuck,
        )

    def _record(
        self, proposal, per_mod, totals, chosen, best, warning, *, fallback, terminated,
        reference_pi=math.nan, reference_scores=None, per_second=False,
    ) -> IterationRecord:
        self.iteration += 1
        if not proposal.spin_only:
            self.flown_views.append(proposal.candidates[chosen].views)
            self.chosen_goals.append(proposal.candidates[chosen].goal)
        self.guard.handed_out(None if proposal.spin_only else proposal.candidates[chosen].goal)
        stop = ""
        if terminated:
            stop = "stuck" if proposal.stuck and not self.termination.terminated else "rule"
        rec = IterationRecord(
            iteration=self.iteration,
            planner="pi",
            candidates=proposal.candidates,
            scores=per_mod,
            totals=totals,
            chosen=int(chosen),
            best_pi=best,
            low_count=self.termination.low_count,
            terminated=terminated,
            spin_only=proposal.spin_only,
            fallback=fallback,
            warning=warning,
            reference_pi=float(reference_pi),
            reference_scores=(np.full(len(MODALITIES), np.nan) if reference_scores is None
                              else np.asarray(reference_scores, dtype=np.float64)),
            stop_reason=stop,
            no_progress=self.guard.idle,
            per_second=per_second,
        )
        self.history.append(rec)
        return rec

    def _spin_set(self, start, yaw0: float, warning: str) -> CandidateSet:
        """A spin in place; when stalled (every goal tried) the exploration is stuck instead."""
        cand = spin_candidate(
            self.builder, start, yaw0, self.sampling.n_views, self.sampling.spin_views
        )
        if self.guard.stalled:
            why = f"stuck: no progress for {self.guard.idle} iterations and {warning}"
            return CandidateSet((cand,), start, float(yaw0), True, why, stuck=True)
        return CandidateSet((cand,), start, float(yaw0), True, f"spinning in place: {warning}")

    def _snap_radius(self, grid: PlanningGrid) -> float:
        return (self.grid_config.radius_cells(grid.resolution) + 2.0) * grid.resolution
