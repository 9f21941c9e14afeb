"""A physical-limit reference for exploration: an oracle tour that knows the ground truth.

The oracle knows the scene. It considers 360-degree panoramas at flight height on a lattice
of ground-truth free positions (with the planner's clearance), knows which objects each
panorama sees (at least ``min_pixels`` pixels of the object within ``max_range``), and builds
a tour greedily: from the spawn (whose panorama is the initial spin, at 0 m), it flies to the
panorama with the most newly seen objects per metre of grid shortest path, until every object
that any panorama sees is covered. ``OracleTour.distance_to(0.8)`` is the distance along the
tour by which 80 % of the scene's objects have been seen.

A planner localizes objects from what it sees (``seen`` is necessary, not sufficient) and
does not know where they are, so its distance to 80 % is at least about the oracle's: the
ratio is how far a planner is from the physical limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ap_sim.camera import intrinsics_from_hfov
from ap_sim.errors import SimError
from ap_sim.ground_truth import default_spawn, ground_truth_objects, yaw_camera_pose
from ap_sim.scene import MAX_BODY_RADIUS, Scene

__all__ = ["OracleConfig", "OracleTour", "oracle_tour", "panorama_objects"]


@dataclass(frozen=True)
class OracleConfig:
    """How the oracle's panoramas and tour are made."""

    flight_height: float = 1.5
    """Height of every panorama and of the tour, m."""
    clearance: float = 0.37
    """Distance to every surface along the tour, m (default: 0.12 m body + 0.25 m obstacle
    inflation of the default profile)."""
    spacing: float = 0.5
    """Lattice spacing of the candidate panoramas, m."""
    resolution: float = 0.1
    """Cell edge of the free-space grid the tour's shortest paths run on, m."""
    width: int = 160
    """Width of each of the panorama's images, pixels (the default profile's camera)."""
    height: int = 120
    """Height of each image, pixels."""
    hfov_deg: float = 90.0
    """Horizontal field of view of each image, degrees."""
    yaw_views: int = 4
    """Images per panorama, at equal yaw steps (4 x 90 degrees cover the full turn)."""
    max_range: float = 8.0
    """Hits farther than this do not count as seen, m (the object map's depth limit)."""
    min_pixels: int = 10
    """Pixels of an object a panorama must see for the object to count as seen."""

    def __post_init__(self) -> None:
        for name in ("spacing", "resolution", "max_range", "hfov_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SimError(f"OracleConfig.{name} must be a finite number > 0, got {value!r}")
        if not 0 < self.clearance <= MAX_BODY_RADIUS:
            raise SimError(
                f"OracleConfig.clearance must lie in (0, {MAX_BODY_RADIUS}] m, got "
                f"{self.clearance!r}"
            )
        for name in ("width", "height", "yaw_views", "min_pixels"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise SimError(f"OracleConfig.{name} must be an int >= 1, got {value!r}")


class OracleTour(NamedTuple):
    """The greedy tour: panoramas in visiting order and what each newly saw."""

    positions: npt.NDArray[np.float64]
    """(K, 3) panorama positions in visiting order (the spawn first), m."""
    distance_m: npt.NDArray[np.float64]
    """(K,) distance flown when each panorama is taken, m (0 for the spawn)."""
    seen: npt.NDArray[np.int64]
    """(K,) objects seen so far after each panorama (cumulative)."""
    objects_total: int
    """Ground-truth objects of the scene (structure excluded)."""
    objects_visible: int
    """Objects that some panorama of the lattice sees."""

    def distance_to(self, fraction: float) -> float:
        """Distance along the tour by which ``fraction`` of all objects were seen (inf: never)."""
        need = math.ceil(fraction * self.objects_total - 1e-9)
        hit = np.flatnonzero(self.seen >= need)
        return float(self.distance_m[hit[0]]) if len(hit) else math.inf


def panorama_objects(
    scene: Scene, positions: npt.ArrayLike, config: OracleConfig | None = None
) -> list[frozenset[int]]:
    """Object ids each panorama sees (``min_pixels`` within ``max_range``).

    Args:
        scene: the scene.
        positions: (K, 3) panorama centres, m.
        config: camera and visibility settings.
    """
    cfg = config or OracleConfig()
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    K = intrinsics_from_hfov(cfg.width, cfg.height, math.radians(cfg.hfov_deg))
    u = (np.arange(cfg.width) + 0.5 - K[0, 2]) / K[0, 0]
    v = (np.arange(cfg.height) + 0.5 - K[1, 2]) / K[1, 1]
    gu, gv = np.meshgrid(u, v)
    rays_cam = np.stack([gu, gv, np.ones_like(gu)], axis=-1).reshape(-1, 3)
    n_cam = np.linalg.norm(rays_cam, axis=1)
    dirs = []
    for k in range(cfg.yaw_views):
        R = yaw_camera_pose(np.zeros(3), 2.0 * math.pi * k / cfg.yaw_views)[:3, :3]
        dirs.append(rays_cam @ R.T)
    dirs_pano = np.concatenate(dirs).astype(np.float32)  # (V * H * W, 3)
    norms = np.tile(n_cam, cfg.yaw_views)
    out: list[frozenset[int]] = []
    for p in pos:
        hits = scene.raycaster.intersect(p.astype(np.float32), dirs_pano)
        ok = (hits.face >= 0) & (hits.t * norms <= cfg.max_range)
        ids = scene.face_object[hits.face[ok]]
        ids = ids[ids >= 0]
        if len(ids) == 0:
            out.append(frozenset())
            continue
        uniq, counts = np.unique(ids, return_counts=True)
        out.append(frozenset(int(i) for i in uniq[counts >= cfg.min_pixels]))
    return out


def _graph(free: npt.NDArray[np.bool_], resolution: float):
    """8-connected graph of the free cells (no diagonal step past a blocked corner)."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r_src, r_dst = slice(0, h - di), slice(di, h)
        c_src, c_dst = slice(max(0, -dj), w - max(0, dj)), slice(max(0, dj), w + min(0, dj))
        ok = free[r_src, c_src] & free[r_dst, c_dst]
        if di and dj:
            ok &= free[r_dst, c_src] & free[r_src, c_dst]
        rows.append(idx[r_src, c_src][ok])
        cols.append(idx[r_dst, c_dst][ok])
        vals.append(np.full(int(ok.sum()), resolution * (math.sqrt(2) if di and dj else 1.0)))
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    return coo_matrix((v, (r, c)), shape=(h * w, h * w)).tocsr()


def oracle_tour(
    scene: Scene, config: OracleConfig | None = None, start: npt.ArrayLike | None = None
) -> OracleTour:
    """Greedy panorama tour of the scene (module docstring).

    Args:
        scene: the scene (ground truth).
        config: settings.
        start: (3,) start position, m (default: ``default_spawn``, the simulator's spawn).

    Raises:
        SimError: no free space at flight height, or the start is not in it.
    """
    cfg = config or OracleConfig()
    fs = scene.free_space(cfg.flight_height, cfg.resolution, cfg.clearance)
    if not fs.free.any():
        raise SimError(
            f"no free space at {cfg.flight_height} m with {cfg.clearance} m clearance"
        )
    start = (
        default_spawn(scene, cfg.flight_height) if start is None
        else np.asarray(start, dtype=np.float64).reshape(3)
    )
    h, w = fs.free.shape
    # The start cell: the free cell nearest the start (the spawn may sit off the lattice).
    _, (ii, jj) = ndimage.distance_transform_edt(~fs.free, return_indices=True)
    c = np.floor((start[:2] - fs.origin[:2]) / cfg.resolution).astype(int)
    c = np.clip(c, 0, [w - 1, h - 1])
    si, sj = int(ii[c[1], c[0]]), int(jj[c[1], c[0]])
    graph = _graph(fs.free, cfg.resolution)
    reach = np.isfinite(dijkstra(graph, directed=False, indices=si * w + sj)).reshape(h, w)
    # Lattice of candidate panoramas: reachable free cells every `spacing` metres.
    step = max(1, int(round(cfg.spacing / cfg.resolution)))
    lattice = np.zeros_like(reach)
    lattice[step // 2 :: step, step // 2 :: step] = True
    cells = np.argwhere(reach & lattice)
    centers = fs.cell_centers()
    cand_pos = centers[cells[:, 0], cells[:, 1]]
    targets = {o.id for o in ground_truth_objects(scene)}
    start_seen = panorama_objects(scene, start[None], cfg)[0] & targets
    views = [s & targets for s in panorama_objects(scene, cand_pos, cfg)]
    visible = set(start_seen).union(*views) if views else set(start_seen)
    seen = set(start_seen)
    order_pos = [start.copy()]
    dist = [0.0]
    count = [len(seen)]
    here = si * w + sj
    travelled = 0.0
    flat = cells[:, 0] * w + cells[:, 1]
    while len(seen) < len(visible):
        d = dijkstra(graph, directed=False, indices=here)[flat]
        gain = np.array([len(v - seen) for v in views], dtype=np.float64)
        score = np.where(gain > 0, gain / (d + cfg.spacing), -np.inf)
        best = int(np.argmax(score))
        if not np.isfinite(score[best]):
            break
        travelled += float(d[best])
        seen |= views[best]
        here = int(flat[best])
        order_pos.append(cand_pos[best].copy())
        dist.append(travelled)
        count.append(len(seen))
    return OracleTour(
        np.asarray(order_pos), np.asarray(dist), np.asarray(count, dtype=np.int64),
        len(targets), len(visible),
    )
