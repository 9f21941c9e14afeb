"""Object localization from observed frames: a sparse semantic voxel map plus DBSCAN.

This follows the paper's evaluation: every observed depth + class image is back-projected
into a 3-D voxel map (0.1 m by default); each voxel collects votes for the classes its points
were seen as; a voxel's class is the argmax of its votes; voxels of one class are clustered
with DBSCAN and each cluster's centroid is a localized object, later matched to ground truth
(``ap_sim.ground_truth.score_objects``).

Storage is sparse and bounded: only voxels that received points are stored, in sorted
``int64`` key arrays (no Python dict per voxel), and the number of stored (voxel, class)
entries is capped by ``max_entries`` (the entries with the fewest votes are evicted first).
Each voxel also keeps the sum of the points that fell in it, so centroids are those of the
observed surface points rather than of voxel centres (no half-voxel bias).

Pure core: numpy and scikit-learn only, no rclpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from sklearn.cluster import DBSCAN

from ap_mapper.errors import MapperError
from ap_msgs_py.camera import back_project, pixel_rays

__all__ = [
    "DETECTION_DTYPE",
    "Detection",
    "IntegrateStats",
    "SemanticVoxelMap",
    "VoxelClasses",
    "detections_to_array",
]

DETECTION_DTYPE = np.dtype(
    [("class_id", np.int32), ("x", np.float64), ("y", np.float64), ("z", np.float64),
     ("n_voxels", np.int64)]
)
"""Structured dtype of :func:`detections_to_array`: class id, centroid (m, ``map``), size."""


class Detection(NamedTuple):
    """One localized object."""

    class_id: int
    """Class id (>= 1; 0 is "none" and never detected)."""
    centroid: npt.NDArray[np.float64]
    """(3,) metres in ``map``: mean of the observed surface points of the cluster."""
    n_voxels: int
    """Number of voxels in the cluster."""


class IntegrateStats(NamedTuple):
    """What one :meth:`SemanticVoxelMap.integrate` call did."""

    n_points: int
    """Pixels back-projected into the map (valid depth, inside the bounds)."""
    n_outside: int
    """Valid pixels whose point fell outside the map bounds (dropped)."""
    n_evicted: int
    """(voxel, class) entries evicted to keep within ``max_entries``."""


class VoxelClasses(NamedTuple):
    """The stored voxels with their winning class, sorted by linear key."""

    keys: npt.NDArray[np.int64]
    """(M,) linear voxel index ``ix + nx * (iy + ny * iz)``."""
    points: npt.NDArray[np.float64]
    """(M, 3) metres: mean of the observed points that fell in each voxel."""
    classes: npt.NDArray[np.int64]
    """(M,) winning class id (0 = none won)."""
    votes: npt.NDArray[np.int64]
    """(M,) votes of the winning class."""


class SemanticVoxelMap:
    """Sparse per-voxel class votes from observed depth + class images.

    Args:
        bounds_min: (3,) metres, lower corner of the mapped box in ``map``.
        bounds_max: (3,) metres, upper corner; every component > ``bounds_min``.
        voxel_size: voxel edge, metres (paper: 0.1).
        n_classes: number of class ids including 0 ("none"); ids >= n_classes are rejected.
        max_entries: cap on stored (voxel, class) entries, bounding memory
            (16 bytes per entry plus 40 per stored voxel).

    Raises:
        MapperError: invalid bounds, voxel size, class count or cap.
    """

    def __init__(
        self,
        bounds_min: npt.ArrayLike,
        bounds_max: npt.ArrayLike,
        voxel_size: float = 0.1,
        n_classes: int = 64,
        max_entries: int = 4_000_000,
    ) -> None:
        lo = np.asarray(bounds_min, dtype=np.float64).reshape(-1)
        hi = np.asarray(bounds_max, dtype=np.float64).reshape(-1)
        if lo.shape != (3,) or hi.shape != (3,):
            raise MapperError(
                f"SemanticVoxelMap bounds must be 3-vectors, got {lo.shape} and {hi.shape}"
            )
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise MapperError(
                f"SemanticVoxelMap bounds must be finite with max > min, got min={lo.tolist()} "
                f"max={hi.tolist()}"
            )
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise MapperError(f"voxel_size must be > 0 metres, got {voxel_size}")
        if int(n_classes) < 2:
            raise MapperError(f"n_classes must be >= 2 (0 = none plus one class), got {n_classes}")
        if int(max_entries) < 1:
            raise MapperError(f"max_entries must be >= 1, got {max_entries}")
        self.bounds_min = lo
        self.bounds_max = hi
        self.voxel_size = float(voxel_size)
        self.n_classes = int(n_classes)
        self.max_entries = int(max_entries)
        self.dims = np.maximum(np.ceil((hi - lo) / self.voxel_size).astype(np.int64), 1)
        """(3,) voxels along x, y, z."""
        if int(np.prod(self.dims)) * self.n_classes >= 2**62:
            raise MapperError(
                f"map of {self.dims.tolist()} voxels x {self.n_classes} classes is too large "
                "to index; use larger voxels or smaller bounds"
            )
        # Per voxel: sorted linear keys, sum of points (m), number of points.
        self._vox_keys = np.zeros(0, dtype=np.int64)
        self._vox_sum = np.zeros((0, 3), dtype=np.float64)
        self._vox_n = np.zeros(0, dtype=np.int64)
        # Per (voxel, class): sorted keys voxel * n_classes + class, vote counts.
        self._vote_keys = np.zeros(0, dtype=np.int64)
        self._vote_n = np.zeros(0, dtype=np.int64)
        self.frames = 0
        """Frames integrated so far."""

    # ------------------------------------------------------------------ properties
    @property
    def n_voxels(self) -> int:
        """Voxels that received at least one point."""
        return int(self._vox_keys.size)

    @property
    def n_entries(self) -> int:
        """Stored (voxel, class) vote entries."""
        return int(self._vote_keys.size)

    # ------------------------------------------------------------------ integration
    def integrate(
        self,
        depth: npt.NDArray[np.floating],
        semantic: npt.NDArray[np.integer],
        K: npt.ArrayLike,
        T_world_cam: npt.ArrayLike,
        max_depth: float = 8.0,
        pixel_stride: int = 1,
    ) -> IntegrateStats:
        """Back-project one frame and add its class votes.

        Args:
            depth: (H, W) float32 metres along the optical axis; ``inf``/``nan``/<= 0 invalid.
            semantic: (H, W) uint16 class id per pixel (0 = none: votes against objects).
            K: (3, 3) intrinsics; pixel (u, v) looks along
                ``((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)``.
            T_world_cam: (4, 4) optical-frame pose in ``map``.
            max_depth: metres; farther pixels are ignored (depth noise grows with range).
            pixel_stride: use every n-th pixel in u and v (1 = all).

        Returns:
            Counts of points used, dropped outside the bounds, and evicted entries.

        Raises:
            MapperError: shapes, dtypes or values that do not match the conventions.
        """
        depth = np.asarray(depth)
        semantic = np.asarray(semantic)
        K = np.asarray(K, dtype=np.float64)
        T = np.asarray(T_world_cam, dtype=np.float64)
        if depth.ndim != 2:
            raise MapperError(f"depth must be (H, W), got shape {depth.shape}")
        if semantic.shape != depth.shape:
            raise MapperError(
                f"semantic image shape {semantic.shape} does not match depth {depth.shape}"
            )
        if not np.issubdtype(semantic.dtype, np.integer):
            raise MapperError(f"semantic image must be integer class ids, got {semantic.dtype}")
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise MapperError(f"K must be (3, 3) with fx, fy > 0, got {K.tolist()}")
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise MapperError(f"T_world_cam must be a finite (4, 4) matrix, got shape {T.shape}")
        if not max_depth > 0:
            raise MapperError(f"max_depth must be > 0 metres, got {max_depth}")
        if int(pixel_stride) < 1:
            raise MapperError(f"pixel_stride must be >= 1, got {pixel_stride}")
        s = int(pixel_stride)
        h, w = depth.shape
        rays = pixel_rays(K, w, h)[::s, ::s]
        d = depth[::s, ::s].astype(np.float64)
        c = semantic[::s, ::s].astype(np.int64)
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(d) & (d > 0) & (d <= max_depth)
        bad = c[valid][(c[valid] >= self.n_classes) | (c[valid] < 0)]
        if bad.size:
            raise MapperError(
                f"semantic image has class id {int(bad[0])} outside 0..{self.n_classes - 1} "
                "(raise n_classes)"
            )
        d, c = d[valid], c[valid]
        points = back_project(d, rays[valid], T)
        self.frames += 1
        return self._add_points(points, c)

    def integrate_points(
        self, points: npt.ArrayLike, classes: npt.ArrayLike
    ) -> IntegrateStats:
        """Add already back-projected points.

        Args:
            points: (N, 3) metres in ``map``.
            classes: (N,) class ids in ``0..n_classes-1``.

        Returns:
            Counts as for :meth:`integrate`.

        Raises:
            MapperError: mismatched shapes or class ids out of range.
        """
        p = np.asarray(points, dtype=np.float64)
        c = np.asarray(classes).astype(np.int64).reshape(-1)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] != c.shape[0]:
            raise MapperError(
                f"points must be (N, 3) with N class ids, got {p.shape} and {c.shape}"
            )
        if c.size and (c.min() < 0 or c.max() >= self.n_classes):
            raise MapperError(f"class ids must be in 0..{self.n_classes - 1}")
        finite = np.all(np.isfinite(p), axis=1)
        return self._add_points(p[finite], c[finite])

    def _add_points(
        self, points: npt.NDArray[np.float64], classes: npt.NDArray[np.int64]
    ) -> IntegrateStats:
        idx = np.floor((points - self.bounds_min) / self.voxel_size).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < self.dims), axis=1)
        n_outside = int(np.count_nonzero(~inside))
        idx, points, classes = idx[inside], points[inside], classes[inside]
        if idx.shape[0] == 0:
            return IntegrateStats(0, n_outside, 0)
        nx, ny, _ = (int(v) for v in self.dims)
        keys = idx[:, 0] + nx * (idx[:, 1] + ny * idx[:, 2])

        # Reduce this frame first (sort N points), then merge into the sorted tables in O(M).
        uniq, inv = np.unique(keys, return_inverse=True)
        sums = np.stack(
            [np.bincount(inv, weights=points[:, j], minlength=uniq.size) for j in range(3)],
            axis=1,
        )
        counts = np.bincount(inv, minlength=uniq.size).astype(np.int64)
        self._vox_keys, (self._vox_sum, self._vox_n) = _merge_sorted(
            self._vox_keys, (self._vox_sum, self._vox_n), uniq, (sums, counts)
        )
        vuniq, vcounts = np.unique(keys * self.n_classes + classes, return_counts=True)
        self._vote_keys, (self._vote_n,) = _merge_sorted(
            self._vote_keys, (self._vote_n,), vuniq, (vcounts.astype(np.int64),)
        )
        n_evicted = self._evict()
        return IntegrateStats(int(keys.size), n_outside, n_evicted)

    def _evict(self) -> int:
        """Drop the least-voted entries beyond ``max_entries`` (and voxels left without votes)."""
        excess = self._vote_keys.size - self.max_entries
        if excess <= 0:
            return 0
        order = np.argsort(self._vote_n, kind="stable")
        keep = np.ones(self._vote_keys.size, dtype=bool)
        keep[order[:excess]] = False
        self._vote_keys, self._vote_n = self._vote_keys[keep], self._vote_n[keep]
        alive = np.isin(self._vox_keys, np.unique(self._vote_keys // self.n_classes))
        self._vox_keys = self._vox_keys[alive]
        self._vox_sum = self._vox_sum[alive]
        self._vox_n = self._vox_n[alive]
        return int(excess)

    # ------------------------------------------------------------------ queries
    def voxel_classes(self) -> VoxelClasses:
        """Every stored voxel with its winning class (argmax of votes, ties to the smaller id).

        Returns:
            Keys, mean observed points, winning classes and their votes, sorted by key.
        """
        if self._vote_keys.size == 0:
            empty = np.zeros(0, np.int64)
            return VoxelClasses(empty, np.zeros((0, 3)), empty, empty)
        vox = self._vote_keys // self.n_classes
        cls = self._vote_keys % self.n_classes
        # Sort by voxel, then votes descending, then class ascending; first row per voxel wins.
        order = np.lexsort((cls, -self._vote_n, vox))
        vox_s = vox[order]
        first = np.ones(vox_s.size, dtype=bool)
        first[1:] = vox_s[1:] != vox_s[:-1]
        win_vox = vox_s[first]
        win_cls = cls[order][first]
        win_n = self._vote_n[order][first]
        pos = np.searchsorted(self._vox_keys, win_vox)
        mean = self._vox_sum[pos] / self._vox_n[pos, None]
        return VoxelClasses(win_vox, mean, win_cls, win_n)

    def voxel_centres(self, keys: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
        """Centres (N, 3) metres of voxels given by linear key."""
        nx, ny, _ = (int(v) for v in self.dims)
        ix = keys % nx
        iy = (keys // nx) % ny
        iz = keys // (nx * ny)
        return self.bounds_min + (np.stack([ix, iy, iz], axis=1) + 0.5) * self.voxel_size

    def localize(
        self,
        min_voxels: int = 5,
        eps: float | None = None,
        min_samples: int = 3,
        min_votes: int = 1,
        ignore_classes: Iterable[int] = (),
    ) -> list[Detection]:
        """Cluster each class's voxels with DBSCAN; one detection per large-enough cluster.

        Args:
            min_voxels: clusters with fewer voxels are dropped (noise, label bleed at edges).
            eps: DBSCAN neighbourhood radius, metres; None = 1.5 voxel sizes (26-connectivity
                of voxel centres reaches sqrt(3) = 1.73 voxels, face/edge neighbours 1.41).
            min_samples: DBSCAN core-point neighbour count (including the point itself).
            min_votes: a voxel's winning class needs at least this many votes.
            ignore_classes: class ids never reported (e.g. wall, floor, ceiling).

        Returns:
            Detections sorted by class id, then by decreasing size.

        Raises:
            MapperError: invalid clustering parameters.
        """
        eps_m = 1.5 * self.voxel_size if eps is None else float(eps)
        if not eps_m > 0:
            raise MapperError(f"eps must be > 0 metres, got {eps}")
        if int(min_samples) < 1 or int(min_voxels) < 1 or int(min_votes) < 1:
            raise MapperError(
                f"min_samples, min_voxels and min_votes must be >= 1, got {min_samples}, "
                f"{min_voxels}, {min_votes}"
            )
        skip = {0, *(int(c) for c in ignore_classes)}
        keys, mean, cls, votes = self.voxel_classes()
        if cls.size == 0:
            return []
        # Cluster on voxel centres (regular spacing makes eps meaningful), report point means.
        centres = self.voxel_centres(keys)
        detections: list[Detection] = []
        for class_id in np.unique(cls):
            if int(class_id) in skip:
                continue
            sel = (cls == class_id) & (votes >= min_votes)
            if np.count_nonzero(sel) < min_voxels:
                continue
            labels = DBSCAN(eps=eps_m, min_samples=int(min_samples)).fit_predict(centres[sel])
            pts = mean[sel]
            found = []
            for label in np.unique(labels):
                if label < 0:
                    continue
                member = labels == label
                n = int(np.count_nonzero(member))
                if n >= min_voxels:
                    found.append(Detection(int(class_id), pts[member].mean(axis=0), n))
            detections.extend(sorted(found, key=lambda d: -d.n_voxels))
        return detections


def _merge_sorted(
    keys: npt.NDArray[np.int64],
    values: tuple[np.ndarray, ...],
    new_keys: npt.NDArray[np.int64],
    new_values: tuple[np.ndarray, ...],
) -> tuple[npt.NDArray[np.int64], tuple[np.ndarray, ...]]:
    """Add ``new_values`` into sorted unique ``keys``: sum where present, insert otherwise."""
    pos = np.searchsorted(keys, new_keys)
    present = pos < keys.size
    present[present] = keys[pos[present]] == new_keys[present]
    merged = []
    for val, add in zip(values, new_values, strict=True):
        val = val.copy()
        val[pos[present]] += add[present]
        merged.append(np.insert(val, pos[~present], add[~present], axis=0))
    return np.insert(keys, pos[~present], new_keys[~present]), tuple(merged)


def detections_to_array(detections: Sequence[Detection]) -> np.ndarray:
    """Detections -> structured array of :data:`DETECTION_DTYPE` (for saving or scoring)."""
    out = np.zeros(len(detections), dtype=DETECTION_DTYPE)
    for i, det in enumerate(detections):
        out[i] = (det.class_id, det.centroid[0], det.centroid[1], det.centroid[2], det.n_voxels)
    return out
