"""Voxel grids over the scene bounds: density-occupancy (EMA, nerfacc-style) and observed."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from ap_mapper import _native
from ap_mapper.errors import MapperError


class VoxelIndexer(nn.Module):
    """Maps world points to voxel indices of a regular grid over axis-aligned bounds."""

    def __init__(
        self, bounds_min: Sequence[float], bounds_max: Sequence[float], voxel_size: float
    ) -> None:
        super().__init__()
        if voxel_size <= 0:
            raise MapperError(f"voxel_size must be positive, got {voxel_size}")
        lo = torch.tensor(bounds_min, dtype=torch.float32)
        hi = torch.tensor(bounds_max, dtype=torch.float32)
        shape = torch.ceil((hi - lo) / voxel_size - 1e-6).long().clamp(min=1)
        self.voxel_size = float(voxel_size)
        self.shape = tuple(int(s) for s in shape)
        self.register_buffer("bounds_min", lo)
        self.register_buffer("bounds_max", lo + shape.float() * voxel_size)

    @property
    def n_cells(self) -> int:
        """Number of voxels."""
        return self.shape[0] * self.shape[1] * self.shape[2]

    def flat_index(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Flat voxel index of points and whether they lie inside the grid.

        Args:
            x: (..., 3) world points, metres.

        Returns:
            index (...,) int64 (clamped into the grid) and inside (...,) bool.
        """
        # Float arithmetic up to the clamp, one conversion at the end: several times faster
        # on the CPU than int64 arithmetic on every coordinate.
        if self.n_cells >= 2**24:  # float32 holds the flat index exactly only below 2**24
            x = x.double()
        g = torch.floor((x - self.bounds_min.to(x.dtype)) * (1.0 / self.voxel_size))
        hi = torch.tensor(self.shape, device=x.device, dtype=g.dtype)
        inside = ((g >= 0) & (g < hi)).all(dim=-1)
        g = torch.minimum(g.clamp(min=0), hi - 1)
        _, sy, sz = self.shape
        flat = (g[..., 0] * sy + g[..., 1]) * sz + g[..., 2]
        return flat.long(), inside

    use_native = True
    """Use the compiled :meth:`ray_index` kernel where it applies (tests set False)."""

    def ray_index(self, origins: Tensor, directions: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
        """:meth:`flat_index` of the points ``origins + directions * t`` along rays.

        The compiled kernel (ap_mapper._native) computes the same float32 operations in one
        pass without building the (R, K, 3) points, bit-identical to the torch path
        (test/test_hashgrid_native.py); it serves float32 CPU tensors of grids under 2^24
        cells, the torch path everything else.

        Args:
            origins: (R, 3) ray origins, metres.
            directions: (R, 3) ray directions.
            t: (R, K) distances along each ray.

        Returns:
            index (R, K) int64 (clamped into the grid) and inside (R, K) bool.
        """
        if self.use_native and self.n_cells < 2**24 and all(
            a.device.type == "cpu" and a.dtype == torch.float32 for a in (origins, directions, t)
        ):
            ops = _native.ops()
            if ops is not None:
                return ops.ray_index(
                    origins.detach().contiguous(), directions.detach().contiguous(),
                    t.detach().contiguous(), self.bounds_min, 1.0 / self.voxel_size, *self.shape,
                )
        pts = origins[:, None, :] + directions[:, None, :] * t[..., None]
        return self.flat_index(pts)

    def centers(self) -> Tensor:
        """(n_cells, 3) voxel centres in flat-index order, metres."""
        axes = [
            self.bounds_min[a] + (torch.arange(self.shape[a], device=self.bounds_min.device) + 0.5)
            * self.voxel_size
            for a in range(3)
        ]
        grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)
        return grid.reshape(-1, 3)


class OccupancyGrid(VoxelIndexer):
    """Density-occupancy grid of one ensemble member, updated like nerfacc's OccGridEstimator.

    `density` holds an EMA-max estimate of the member's density per voxel (1/m); a voxel is
    occupied when `density * ref_step > threshold`. A fresh grid is all occupied.
    """

    def __init__(
        self,
        bounds_min: Sequence[float],
        bounds_max: Sequence[float],
        voxel_size: float,
        *,
        ref_step: float,
        threshold: float = 0.01,
        ema_decay: float = 0.95,
    ) -> None:
        super().__init__(bounds_min, bounds_max, voxel_size)
        self.ref_step = float(ref_step)
        self.threshold = float(threshold)
        self.ema_decay = float(ema_decay)
        # Barely occupied before the first update: every voxel is sampled, and the coarse
        # transmittance along a fresh grid stays high across the whole scene.
        init = 1.5 * max(self.threshold, 1e-6) / self.ref_step
        self.register_buffer("density", torch.full((self.n_cells,), init))
        self.register_buffer("binary", torch.ones(self.n_cells, dtype=torch.bool))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def update(
        self,
        density_fn: Callable[[Tensor], Tensor],
        *,
        warmup: bool,
        n_cells: int,
        generator: torch.Generator | None = None,
    ) -> None:
        """Re-evaluate the density at one random point in some voxels and refresh the grid.

        Args:
            density_fn: maps (M, 3) points to (M,) densities, 1/m.
            warmup: evaluate every voxel (else n_cells: half random, half occupied).
            n_cells: voxels per update after warm-up.
            generator: random generator on the grid's device.
        """
        dev = self.density.device
        if warmup or n_cells >= self.n_cells:
            cells = torch.arange(self.n_cells, device=dev)
        else:
            half = max(1, n_cells // 2)
            rand = torch.randint(0, self.n_cells, (half,), device=dev, generator=generator)
            occupied = torch.nonzero(self.binary).squeeze(-1)
            if occupied.numel() > 0:
                pick = torch.randint(
                    0, occupied.numel(), (half,), device=dev, generator=generator
                )
                cells = torch.unique(torch.cat([rand, occupied[pick]]))
            else:
                cells = rand.unique()
        jitter = torch.rand(cells.numel(), 3, device=dev, generator=generator)
        sz, sy = self.shape[2], self.shape[1]
        ijk = torch.stack([cells // (sy * sz), (cells // sz) % sy, cells % sz], dim=-1)
        x = self.bounds_min + (ijk.float() + jitter) * self.voxel_size
        new = density_fn(x).float()
        first = self.updates.item() == 0
        old = self.density[cells]
        self.density[cells] = new if first else torch.maximum(old * self.ema_decay, new)
        self.binary.copy_(self.density * self.ref_step > self.threshold)
        self.updates += 1

    def occupied(self) -> Tensor:
        """(X, Y, Z) bool occupancy for empty-space skipping (conservative: low threshold)."""
        return self.binary.reshape(self.shape)

    def solid(self, alpha: float) -> Tensor:
        """(X, Y, Z) bool: voxels whose opacity across one voxel, 1 - exp(-sigma v), > alpha.

        This is the obstacle test for planning. The skipping test of :meth:`occupied` keeps
        any voxel that might hold a little density, which would leave no free space at all
        early in training.
        """
        opacity = 1.0 - torch.exp(-self.density * self.voxel_size)
        return (opacity > alpha).reshape(self.shape)


class ObservedGrid(VoxelIndexer):
    """Which voxels some observed depth ray has passed through or ended in (else unknown)."""

    def __init__(
        self, bounds_min: Sequence[float], bounds_max: Sequence[float], voxel_size: float
    ) -> None:
        super().__init__(bounds_min, bounds_max, voxel_size)
        self.register_buffer("observed", torch.zeros(self.n_cells, dtype=torch.bool))
        self.register_buffer("hits", torch.zeros(self.n_cells, dtype=torch.int32))
        self.register_buffer("passes", torch.zeros(self.n_cells, dtype=torch.int32))

    @torch.no_grad()
    def integrate(
        self, origins: Tensor, directions: Tensor, ranges: Tensor, hit: Tensor
    ) -> None:
        """Mark the voxels along observed rays.

        Args:
            origins: (R, 3) ray origins, metres.
            directions: (R, 3) unit directions.
            ranges: (R,) distance along each ray that was seen free, metres (finite).
            hit: (R,) whether the ray ended on a surface at `ranges` (its voxel gets a hit).
        """
        if origins.shape[0] == 0:
            return
        step = self.voxel_size * 0.5
        n = int(torch.ceil(ranges.max() / step).item()) + 1
        t = torch.arange(n, device=origins.device, dtype=origins.dtype) * step  # (S,)
        t = torch.minimum(t[None, :], ranges[:, None])  # (R, S)
        idx, inside = self.ray_index(origins, directions, t)
        self.observed[idx[inside]] = True
        # Passes: each ray counts once in every voxel it crossed before the one it ended in.
        first = torch.ones_like(inside)
        first[:, 1:] = idx[:, 1:] != idx[:, :-1]
        end, end_inside = (a[:, 0] for a in self.ray_index(origins, directions, ranges[:, None]))
        before = inside & first & (idx != end[:, None])
        self.passes.index_add_(
            0, idx[before], torch.ones_like(idx[before], dtype=torch.int32)
        )
        sel = hit & end_inside
        self.hits.index_add_(0, end[sel], torch.ones_like(end[sel], dtype=torch.int32))

    def grid(self) -> Tensor:
        """(X, Y, Z) bool observed mask."""
        return self.observed.reshape(self.shape)

    def closed(self, radius: int) -> Tensor:
        """(n_cells,) bool observed mask after a morphological closing of `radius` voxels.

        Dilation then erosion with a (2 radius + 1)^3 cube: fills unobserved holes up to
        2 radius voxels across that observed voxels surround (what the sparse marking rays
        left out between them) while the boundary of observed space stays where it was.
        Voxels outside the grid count as observed for the erosion, so the border is kept.
        """
        if radius <= 0:
            return self.observed.clone()
        import torch.nn.functional as F

        k = 2 * radius + 1
        x = self.observed.reshape(1, 1, *self.shape).float()
        dil = F.max_pool3d(x, k, stride=1, padding=radius)
        ero = -F.max_pool3d(
            F.pad(-dil, (radius,) * 6, value=-1.0), k, stride=1, padding=0
        )
        return (ero > 0.5).reshape(-1) | self.observed


__all__ = [
    "ObservedGrid",
    "OccupancyGrid",
    "VoxelIndexer",
]
