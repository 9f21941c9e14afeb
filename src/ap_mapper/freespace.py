"""Free space from the ensemble, its slice at flight height and the occupied voxels.

Occupied if either member's grid says so, unknown where no observed ray has passed, free
otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import torch

from ap_mapper.errors import MapperError

UNKNOWN, FREE, OCCUPIED = -1, 0, 100

VOXEL_DTYPE = np.dtype(
    [("x", np.float32), ("y", np.float32), ("z", np.float32), ("class_id", np.uint16)]
)
"""Fields of the /mapper/voxels cloud: voxel centre (metres) and ensemble class id."""


class VoxelState(NamedTuple):
    """3-D free-space classification."""

    state: npt.NDArray[np.int8]
    """(X, Y, Z) -1 unknown, 0 free, 100 occupied (nav_msgs values)."""
    origin: npt.NDArray[np.float64]
    """(3,) lower corner of voxel (0, 0, 0), metres."""
    voxel_size: float
    """Voxel edge, metres."""


def planning_obstacles(
    solid: Sequence[torch.Tensor | np.ndarray],
    hits: torch.Tensor | np.ndarray,
    passes: torch.Tensor | np.ndarray,
    hit_occupied: int,
    free_passes: int,
) -> list[np.ndarray]:
    """Per-member obstacle grids for :func:`classify_voxels`, with the observation evidence.

    A member's solid voxel stays an obstacle unless at least ``free_passes`` observed rays
    crossed it and ended beyond (0: never overridden); voxels where at least ``hit_occupied``
    rays ended are obstacles whatever the members say (0: no such rule).

    Args:
        solid: per member (X, Y, Z) bool, opacity above the planning threshold.
        hits: (X, Y, Z) int, observed rays that ended in each voxel.
        passes: (X, Y, Z) int, observed rays that crossed each voxel and ended beyond it.
        hit_occupied: see above.
        free_passes: see above.

    Returns:
        One (X, Y, Z) bool grid per member, plus the hit grid when ``hit_occupied`` > 0.
    """
    hits = np.asarray(hits)
    passes = np.asarray(passes)
    seen_free = passes >= free_passes if free_passes > 0 else np.zeros(passes.shape, bool)
    out = [np.asarray(g, dtype=bool) & ~seen_free for g in solid]
    if hit_occupied > 0:
        out.append(hits >= hit_occupied)
    return out


def unconfirmed_solid(
    solid: Sequence[torch.Tensor | np.ndarray],
    hits: torch.Tensor | np.ndarray,
    passes: torch.Tensor | np.ndarray,
    free_passes: int,
) -> np.ndarray:
    """Voxels only a member's extrapolation calls solid: no observed ray ended in them.

    Rays crossed them, fewer than ``free_passes`` (else they are free), and none ended there,
    yet some member puts density in them. An undertrained member does this along the edges
    of what it has seen through a doorway; as obstacles those voxels fence the seen part of
    a room off from the rest of it. :func:`classify_voxels` is given them as unobserved, so
    they stay impassable but count as unknown, the boundary of known space, again.

    Args:
        solid: per member (X, Y, Z) bool, opacity above the planning threshold.
        hits: (X, Y, Z) int, observed rays that ended in each voxel.
        passes: (X, Y, Z) int, observed rays that crossed each voxel and ended beyond it.
        free_passes: the free-space rule's count (0: no such rule).

    Returns:
        (X, Y, Z) bool.
    """
    hits = np.asarray(hits)
    passes = np.asarray(passes)
    any_solid = np.zeros(hits.shape, bool)
    for g in solid:
        any_solid |= np.asarray(g, dtype=bool)
    out = any_solid & (hits == 0) & (passes > 0)
    if free_passes > 0:
        out &= passes < free_passes
    return out


def classify_voxels(
    occupied: Sequence[torch.Tensor | np.ndarray],
    observed: torch.Tensor | np.ndarray,
    origin: Sequence[float],
    voxel_size: float,
) -> VoxelState:
    """Combine the members' occupancy with the observed mask.

    Args:
        occupied: per member (X, Y, Z) bool occupancy.
        observed: (X, Y, Z) bool, voxels some depth ray passed through or ended in.
        origin: (3,) grid lower corner, metres.
        voxel_size: voxel edge, metres.

    Returns:
        VoxelState: unknown where not observed, else occupied if any member says so, else free.
    """
    obs = np.asarray(observed, dtype=bool)
    if not occupied:
        raise MapperError("classify_voxels needs at least one member grid")
    occ = np.zeros_like(obs)
    for g in occupied:
        g = np.asarray(g, dtype=bool)
        if g.shape != obs.shape:
            raise MapperError(f"member grid shape {g.shape} differs from observed {obs.shape}")
        occ |= g
    state = np.full(obs.shape, UNKNOWN, np.int8)
    state[obs & ~occ] = FREE
    state[obs & occ] = OCCUPIED
    return VoxelState(state, np.asarray(origin, np.float64), float(voxel_size))


def planning_voxels(
    solid: Sequence[torch.Tensor | np.ndarray],
    hits: torch.Tensor | np.ndarray,
    passes: torch.Tensor | np.ndarray,
    observed: torch.Tensor | np.ndarray,
    origin: Sequence[float],
    voxel_size: float,
    *,
    hit_occupied: int,
    free_passes: int,
    unconfirmed_unknown: bool,
) -> VoxelState:
    """The planning map from the members' solid grids and the observation evidence.

    :func:`unconfirmed_solid` voxels become unobserved (with ``unconfirmed_unknown``), then
    :func:`planning_obstacles` and :func:`classify_voxels`; the arguments are theirs.
    """
    obs = np.asarray(observed, dtype=bool)
    if unconfirmed_unknown:
        obs = obs & ~unconfirmed_solid(solid, hits, passes, free_passes)
    occupied = planning_obstacles(solid, hits, passes, hit_occupied, free_passes)
    return classify_voxels(occupied, obs, origin, voxel_size)


def height_slice(
    vox: VoxelState, height: float, half_height: float = 0.0
):  # -> ap_msgs_py.occupancy.GridMap
    """2-D grid at `height`: the voxel layers overlapping [height - h, height + h].

    h = max(half_height, v / 2): a body of that vertical half-extent flying at `height`
    touches only these layers. A cell is occupied if any layer is, else unknown if any
    layer is, else free.

    Returns:
        ap_msgs_py.occupancy.GridMap (rows = y, columns = x) with origin z = height.
    """
    from ap_msgs_py.occupancy import GridMap

    v, z0 = vox.voxel_size, vox.origin[2]
    nz = vox.state.shape[2]
    h = max(float(half_height), 0.5 * v)
    # Layers that only touch the band at its edge (to rounding) are left out.
    k0 = int(np.floor((height - h - z0) / v + 1e-6))
    k1 = int(np.ceil((height + h - z0) / v - 1e-6))
    k0, k1 = max(k0, 0), min(k1, nz)
    if k1 <= k0:
        raise MapperError(
            f"flight height {height} m is outside the grid z range [{z0}, {z0 + nz * v}] m"
        )
    band = vox.state[:, :, k0:k1]  # (X, Y, k)
    out = np.where((band == OCCUPIED).any(-1), OCCUPIED,
                   np.where((band == UNKNOWN).any(-1), UNKNOWN, FREE)).astype(np.int8)
    origin = np.array([vox.origin[0], vox.origin[1], height])
    return GridMap(np.ascontiguousarray(out.T), v, origin, height)


def occupied_voxels(vox: VoxelState, classes: np.ndarray | None = None) -> np.ndarray:
    """Centres of occupied voxels as a structured array (VOXEL_DTYPE).

    Args:
        vox: the classification.
        classes: (n_occupied,) class ids in the order of np.nonzero(state == 100), or None (0).

    Returns:
        (n_occupied,) structured array.
    """
    ijk = np.argwhere(vox.state == OCCUPIED)
    out = np.zeros(len(ijk), VOXEL_DTYPE)
    c = vox.origin + (ijk + 0.5) * vox.voxel_size
    out["x"], out["y"], out["z"] = c[:, 0], c[:, 1], c[:, 2]
    if classes is not None:
        out["class_id"] = np.asarray(classes, np.uint16)
    return out


def occupied_centers(vox: VoxelState) -> np.ndarray:
    """(n_occupied, 3) float32 occupied-voxel centres, metres."""
    ijk = np.argwhere(vox.state == OCCUPIED)
    return (vox.origin + (ijk + 0.5) * vox.voxel_size).astype(np.float32)


__all__ = [
    "VOXEL_DTYPE",
    "VoxelState",
    "classify_voxels",
    "height_slice",
    "occupied_centers",
    "occupied_voxels",
    "planning_obstacles",
    "planning_voxels",
    "unconfirmed_solid",
]
