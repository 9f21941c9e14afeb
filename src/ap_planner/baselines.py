"""The two baselines of the paper, without the NeRF: frontier and frequency exploration.

Both keep their own 2-D map at flight height from the observed depth images: the pixels whose
ray ends (hit, or range limit) within ``band`` of the flight height are ray cast in 2-D from
the camera; the cells a ray passes are seen free, the cell it hits is seen occupied. Per cell
we count ``hits`` and ``passes`` (frames, not rays) and ``seen`` (frames in which the cell was
in the camera's depth-limited field of view, i.e. passed or hit).

* **frontier**: frontiers are known-free cells with an unknown 4-neighbour, clustered with
  8-connectivity (``scipy.ndimage.label``), clusters below ``min_frontier_cells`` dropped. The
  goal is the closest (path length) reachable frontier cell not within ``visited_radius`` of
  an earlier goal; the trajectory ends with the 2 pi spin.
* **frequency**: a goal is drawn over the reachable traversable cells with probability
  ``exp(-beta (c_i - min_j c_j))`` where ``c_i`` is the cell's ``seen`` count.

Both use the same trajectory machinery (path, time allocation, min-snap, ballerina yaw) as
the predictive-information planner, so the comparison is on equal terms.

Observation ingestion: the frames are paired by the same ``ap_msgs_py.sync``
synchroniser and their pixels become rays by the same ``ap_msgs_py.camera.pixel_rays`` as in
the mapper and the launcher's monitor; only the map they feed differs. :class:`ObservedSlice`
is the baselines' own 2-D slice, not the mapper's 3-D ``ap_mapper.occupancy.ObservedGrid``:
the paper's baselines see no NeRF and no mapper state, the planner package never imports
the mapper (it may run on another machine), and a 2-D count map in numpy is what frontier
and visit-frequency rules are defined on.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from ap_msgs_py.camera import pixel_rays
from ap_msgs_py.occupancy import FREE, OCCUPIED, UNKNOWN, GridMap

from .config import BaselineConfig, GridConfig, PlannerConfig, SamplingConfig
from .errors import PlannerError
from .grid import build_planning_grid
from .grid import shortest_paths as dijkstra_paths
from .information import MODALITIES
from .planner import (
    CandidateSet,
    IterationRecord,
    TrajectoryBuilder,
    candidate_to_goal,
    reachable_goal_cells,
    spin_candidate,
)
from .progress import ProgressGuard

__all__ = [
    "BaselinePlanner",
    "ObservedSlice",
    "frequency_distribution",
    "frontier_clusters",
    "frontier_mask",
]


class ObservedSlice:
    """Free / occupied / unknown counts at flight height, from depth images."""

    def __init__(
        self,
        shape: tuple[int, int],
        resolution: float,
        origin: npt.ArrayLike,
        flight_height: float,
        config: BaselineConfig | None = None,
    ) -> None:
        """Empty (all unknown) map.

        Args:
            shape: (H, W) cells, row = y, col = x.
            resolution: cell edge, m.
            origin: (2,) or (3,) corner of cell (0, 0), m.
            flight_height: z of the slice, m.
            config: band, range and occupancy rule.
        """
        if len(shape) != 2 or min(shape) < 1:
            raise PlannerError(f"observed grid shape must be (H >= 1, W >= 1), got {shape}")
        if not resolution > 0:
            raise PlannerError(f"observed grid resolution must be > 0 m, got {resolution}")
        self.config = config or BaselineConfig()
        self.shape = (int(shape[0]), int(shape[1]))
        self.resolution = float(resolution)
        self.origin = np.asarray(origin, dtype=np.float64).reshape(-1)[:2].copy()
        self.flight_height = float(flight_height)
        self.hits = np.zeros(self.shape, dtype=np.int32)
        self.passes = np.zeros(self.shape, dtype=np.int32)
        self.seen = np.zeros(self.shape, dtype=np.int32)
        self.frames = 0

    @classmethod
    def like(
        cls, grid: GridMap, flight_height: float, config: BaselineConfig | None = None
    ) -> ObservedSlice:
        """An empty map with the geometry (shape, resolution, origin) of ``grid``."""
        return cls(grid.data.shape, grid.resolution, grid.origin, flight_height, config)

    def integrate(self, depth: npt.ArrayLike, K: npt.ArrayLike, T_world_cam: npt.ArrayLike) -> int:
        """Ray cast one depth image into the map.

        Args:
            depth: (H, W) metres along the optical axis; +inf = no hit, nan = invalid.
            K: (3, 3) intrinsics.
            T_world_cam: (4, 4) optical-frame pose in ``map``.

        Returns:
            Number of rays cast (pixels in the band).
        """
        depth = np.asarray(depth, dtype=np.float64)
        K = np.asarray(K, dtype=np.float64)
        T = np.asarray(T_world_cam, dtype=np.float64)
        if depth.ndim != 2 or K.shape != (3, 3) or T.shape != (4, 4):
            raise PlannerError(
                f"need depth (H, W), K (3, 3), T (4, 4); got {depth.shape}, {K.shape}, {T.shape}"
            )
        h, w = depth.shape
        rays = pixel_rays(K, w, h).reshape(-1, 3)
        z = depth.reshape(-1)
        valid = ~np.isnan(z) & (z > 0)
        norm = np.linalg.norm(rays, axis=1)
        rng_ray = np.where(np.isfinite(z), z * norm, np.inf)
        hit = valid & (rng_ray <= self.config.max_range)
        length = np.where(hit, rng_ray, self.config.max_range)
        dirs = rays @ T[:3, :3].T / norm[:, None]
        origin = T[:3, 3]
        ends = origin[None, :] + dirs * length[:, None]
        band = valid & (np.abs(ends[:, 2] - self.flight_height) <= self.config.band)
        if not band.any():
            self.frames += 1
            return 0
        ends = ends[band]
        hit = hit[band]
        start = origin[:2]
        d2 = ends[:, :2] - start[None, :]
        l2 = np.linalg.norm(d2, axis=1)
        step = 0.5 * self.resolution
        n_s = int(np.ceil(l2.max() / step)) + 1
        frac = np.arange(n_s) * step
        pts = (
            start[None, None, :]
            + (d2 / np.maximum(l2, 1e-12)[:, None])[:, None, :] * frac[None, :, None]
        )
        inside_ray = frac[None, :] < l2[:, None] - 1e-9
        free_mask = self._mask(pts[inside_ray])
        hit_mask = self._mask(ends[hit, :2])
        free_mask &= ~hit_mask
        self.passes += free_mask
        self.hits += hit_mask
        self.seen += free_mask | hit_mask
        self.frames += 1
        return int(band.sum())

    def _mask(self, xy: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        mask = np.zeros(self.shape, dtype=bool)
        if len(xy) == 0:
            return mask
        col = np.floor((xy[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((xy[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        ok = (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        mask[row[ok], col[ok]] = True
        return mask

    def occupancy(self) -> npt.NDArray[np.int8]:
        """(H, W) int8: 100 occupied, 0 free, -1 unknown."""
        total = self.hits + self.passes
        occ = (self.hits > 0) & (self.hits >= self.config.occupied_ratio * total)
        data = np.full(self.shape, UNKNOWN, dtype=np.int8)
        data[total > 0] = FREE
        data[occ] = OCCUPIED
        return data

    def to_grid_map(self) -> GridMap:
        """The map as an ``ap_msgs_py.occupancy.GridMap`` at flight height."""
        origin = np.array([self.origin[0], self.origin[1], self.flight_height])
        return GridMap(self.occupancy(), self.resolution, origin)


def frontier_mask(data: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """(H, W) known-free cells with at least one unknown 4-neighbour.

    Args:
        data: (H, W) occupancy values (-1 unknown, 0 free, > 0 occupied).
    """
    data = np.asarray(data)
    unknown = data < 0
    near_unknown = ndimage.binary_dilation(
        unknown, structure=ndimage.generate_binary_structure(2, 1)
    )
    return (data == 0) & near_unknown


def frontier_clusters(
    mask: npt.ArrayLike, min_cells: int = 1
) -> tuple[npt.NDArray[np.int32], int]:
    """Label 8-connected frontier clusters, dropping those smaller than ``min_cells``.

    Returns:
        (H, W) labels (0 = none, 1..n) and n.
    """
    labels, n = ndimage.label(np.asarray(mask, dtype=bool), structure=np.ones((3, 3), bool))
    if n == 0:
        return labels.astype(np.int32), 0
    sizes = np.bincount(labels.ravel())
    keep = np.flatnonzero(sizes >= min_cells)
    keep = keep[keep > 0]
    relabel = np.zeros(n + 1, dtype=np.int32)
    relabel[keep] = np.arange(1, len(keep) + 1)
    return relabel[labels], int(len(keep))


def weighted_order(weights: npt.ArrayLike, rng: np.random.Generator) -> npt.NDArray[np.int64]:
    """All indices of (G,) ``weights`` in a random order drawn without replacement.

    Efraimidis-Spirakis keys ``u^(1/w)`` (compared as ``log(u) / w``): the first index is
    drawn with probability proportional to its weight, and so on. Zero weights (a
    distribution whose tail underflowed) come last instead of failing, which
    ``rng.choice(..., replace=False, p=...)`` does when fewer weights than draws are non-zero.
    """
    w = np.asarray(weights, dtype=np.float64)
    with np.errstate(divide="ignore"):
        keys = np.log(rng.random(len(w))) / w
    return np.argsort(-keys, kind="stable")


def frequency_distribution(counts: npt.ArrayLike, beta: float) -> npt.NDArray[np.float64]:
    """(G,) probabilities ``exp(-beta (c_i - min_j c_j))``, normalised, for counts (G,)."""
    c = np.asarray(counts, dtype=np.float64)
    if c.ndim != 1 or len(c) == 0:
        raise PlannerError(f"need a non-empty (G,) array of counts, got shape {c.shape}")
    w = np.exp(-float(beta) * (c - c.min()))
    return w / w.sum()


class BaselinePlanner:
    """Frontier or frequency exploration on the planner's own observed map."""

    def __init__(
        self,
        mode: str,
        observed: ObservedSlice,
        config: PlannerConfig | None = None,
        seed: int | None = None,
    ) -> None:
        """Planner for ``mode`` (``frontier`` or ``frequency``) over ``observed``."""
        if mode not in ("frontier", "frequency"):
            raise PlannerError(f"baseline mode must be 'frontier' or 'frequency', got {mode!r}")
        config = config or PlannerConfig(planner=mode)
        self.mode = mode
        self.observed = observed
        self.config = config
        self.grid_config: GridConfig = config.grid
        self.sampling: SamplingConfig = config.sampling
        self.baseline: BaselineConfig = config.baseline
        self.builder = TrajectoryBuilder(config.timing, config.yaw, config.minsnap)
        self.rng = np.random.default_rng(config.seed if seed is None else seed)
        self.visited: list[npt.NDArray[np.float64]] = []
        self.guard = ProgressGuard(config.progress)
        self.iteration = 0
        self.no_frontier_count = 0
        self.history: list[IterationRecord] = []

    @property
    def terminated(self) -> bool:
        """Frontier: no reachable frontier for ``patience`` iterations in a row."""
        patience = self.config.information.patience
        return self.mode == "frontier" and self.no_frontier_count >= patience

    def plan(self, start: npt.ArrayLike, yaw0: float) -> IterationRecord:
        """Choose a goal and build its trajectory; a spin in place (warning) if none is left.

        Goals that failed recently are skipped; when the planner is stalled (no progress, see
        :mod:`ap_planner.progress`) every remaining goal is tried, and if none can be built
        the exploration ends with ``stop_reason = "stuck"``.
        """
        start = np.asarray(start, dtype=np.float64).reshape(3)
        occupancy = self.observed.occupancy()
        grid = build_planning_grid(self.observed.to_grid_map(), self.grid_config)
        it = self.iteration + 1
        self.guard.begin(it, start, int(np.count_nonzero(occupancy >= 0)))
        snap = (self.grid_config.radius_cells(grid.resolution) + 2.0) * grid.resolution
        n_views = self.sampling.n_views
        try:
            paths = dijkstra_paths(grid, start[:2], snap_radius=snap)
        except PlannerError as err:
            return self._spin(start, yaw0, f"no path from the body: {err}")
        goals = reachable_goal_cells(grid, paths, start, self.sampling.min_goal_distance)
        if self.mode == "frontier":
            labels, _ = frontier_clusters(
                frontier_mask(occupancy), self.baseline.min_frontier_cells
            )
            # Frontier cells lie next to unknown space, inside the planning grid's margin:
            # the goals are the traversable cells within two cells of a kept cluster.
            labels = ndimage.grey_dilation(labels, size=(5, 5))
            goals = goals[labels[goals[:, 0], goals[:, 1]] > 0] if len(goals) else goals
            if len(goals) and self.visited:
                xy = grid.cell_to_world(goals)
                past = np.asarray(self.visited)[:, :2]
                d = np.linalg.norm(xy[:, None, :] - past[None, :, :], axis=-1).min(axis=1)
                goals = goals[d > self.baseline.visited_radius]
            if len(goals) == 0:
                self.no_frontier_count += 1
                # Frontier's own rule decides when this ends (patience), not the watchdog.
                return self._spin(start, yaw0, "no reachable unvisited frontier", may_stick=False)
            self.no_frontier_count = 0
        goals = goals[~self.guard.blocked(grid.cell_to_world(goals))] if len(goals) else goals
        if len(goals) == 0:
            return self._spin(start, yaw0, "every reachable goal failed recently")
        if self.mode == "frontier":
            dist = paths.distance[goals[:, 0], goals[:, 1]]
            order = np.argsort(dist, kind="stable")
            scores = -dist
        else:
            probs = frequency_distribution(
                self.observed.seen[goals[:, 0], goals[:, 1]], self.baseline.beta
            )
            order = weighted_order(probs, self.rng)
            scores = probs
        if not self.guard.stalled:
            order = order[: max(1, self.sampling.n_candidates)]
        errors = []
        for idx in order:
            cell = (int(goals[idx, 0]), int(goals[idx, 1]))
            try:
                cand = candidate_to_goal(
                    self.builder,
                    grid,
                    paths,
                    start,
                    yaw0,
                    cell,
                    self.config.flight_height,
                    n_views,
                    self.sampling.spin_views,
                )
            except PlannerError as err:
                errors.append(str(err))
                self.guard.goal_failed(grid.cell_to_world(goals[idx]), it, str(err))
                continue
            if self.guard.hopeless:
                return self._spin(start, yaw0, "flying to every goal tried changed nothing")
            self.visited.append(cand.goal)
            notes = [self.guard.stall_message()] if self.guard.stalled else []
            if errors:
                notes.append(f"{len(errors)} goal(s) failed first: {errors[0]}")
            warning = "; ".join(notes)
            return self._record(
                CandidateSet((cand,), start, float(yaw0), False, warning),
                float(scores[idx]),
                warning,
            )
        return self._spin(start, yaw0, f"every goal failed: {errors[0]}")

    def _spin(self, start, yaw0: float, why: str, may_stick: bool = True) -> IterationRecord:
        """A spin in place; when stalled (every goal tried) the exploration is stuck instead."""
        cand = spin_candidate(
            self.builder, start, yaw0, self.sampling.n_views, self.sampling.spin_views
        )
        stuck = may_stick and self.guard.stalled and not self.terminated
        if stuck:
            warning = f"stuck: no progress for {self.guard.idle} iterations and {why}"
        else:
            warning = f"spinning in place: {why}"
        return self._record(
            CandidateSet((cand,), start, float(yaw0), True, warning, stuck=stuck),
            float("nan"),
            warning,
        )

    def _record(self, proposal: CandidateSet, score: float, warning: str) -> IterationRecord:
        self.iteration += 1
        self.guard.handed_out(None if proposal.spin_only else proposal.candidates[0].goal)
        terminated = self.terminated or proposal.stuck
        stop = ("rule" if self.terminated else "stuck") if terminated else ""
        rec = IterationRecord(
            iteration=self.iteration,
            planner=self.mode,
            candidates=proposal.candidates,
            scores=np.full((1, len(MODALITIES)), np.nan),
            totals=np.array([score]),
            chosen=0,
            best_pi=float("nan"),
            low_count=self.no_frontier_count,
            terminated=terminated,
            spin_only=proposal.spin_only,
            fallback=False,
            warning=warning,
            stop_reason=stop,
            no_progress=self.guard.idle,
        )
        self.history.append(rec)
        return rec
