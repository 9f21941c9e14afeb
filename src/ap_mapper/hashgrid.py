"""Multi-resolution hash-grid encoding (Instant-NGP), trilinear so continuous.

Two implementations with the same results: plain torch (any device), and on the CPU the
compiled kernels of `_hashgrid.cpp` (ap_mapper._native: one pass per point for the index
math, weights and gather, one for the backward scatter), used when they build; the
environment variable AP_MAPPER_NATIVE=0 or `HashGrid.use_native = False` forces torch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ap_mapper import _native
from ap_mapper.errors import MapperError

_PRIMES = (1, 2654435761, 805459861)
"""Instant-NGP's spatial-hash primes (member 0, and every member with a shared design)."""
_MORE_PRIMES = (3674653429, 2097192037, 1434869437, 2165219737, 2246822519, 3266489917,
                668265263, 374761393)
"""Further large primes (tiny-cuda-nn's list, then xxHash's): the y and z multipliers of
members 1, 2, ... when the members' hash grids are independent."""


def _as_i32(p: int) -> int:
    # int32 (two's complement): int32 products wrap like Instant-NGP's uint32 hash, and the
    # low bits that index the table equal those of exact int64 products.
    return p - 2**32 if p >= 2**31 else p


def member_hash_design(member: int, n_members: int, independent: bool) -> tuple[
    tuple[int, int, int], tuple[float, float, float]
]:
    """Spatial-hash primes and lattice offset (fractions of a cell) of one ensemble member.

    Shared design: every member uses Instant-NGP's primes and no offset. Independent: member
    k > 0 takes two further primes for y and z, and every member's lattice is shifted by
    k / n_members of a cell along each axis (the members' cell corners interleave).
    """
    if not independent or member == 0:
        return _PRIMES, (0.0, 0.0, 0.0)
    pool = _MORE_PRIMES
    i = (2 * (member - 1)) % len(pool)
    primes = (1, pool[i], pool[(i + 1) % len(pool)])
    f = float(member) / float(n_members)
    return primes, (f, f, f)



class _WeightedGather(torch.autograd.Function):
    """out[n] = sum_c w[n, c] * table[idx[n, c]], with a scatter (index_add) backward.

    torch's generic gather backward (index_put with accumulate) is several times slower on
    the CPU than index_add_, which dominates a training step; this Function fixes that.
    With `in_place` and an existing `table.grad`, the scatter goes straight into it (no
    fresh table-sized allocation per step, which costs page faults on the CPU); the trainer
    enables this and zeroes grads with set_to_none=False.
    """

    @staticmethod
    def forward(  # noqa: D102
        ctx, table: Tensor, idx: Tensor, w: Tensor, in_place: bool, touched: Tensor | None
    ) -> Tensor:
        ctx.save_for_backward(table, idx, w)
        ctx.in_place = in_place
        ctx.touched = touched
        return F.embedding_bag(idx, table, per_sample_weights=w, mode="sum")

    @staticmethod
    def backward(  # noqa: D102
        ctx, grad_out: Tensor
    ) -> tuple[Tensor | None, None, Tensor | None, None, None]:
        table, idx, w = ctx.saved_tensors
        grad_table = grad_w = None
        if ctx.needs_input_grad[0]:
            if ctx.touched is not None:
                ctx.touched[idx.reshape(-1)] = 1
            f = table.shape[1]
            rows = (grad_out[:, None, :] * w[..., None]).reshape(-1)  # (N * 8 * F,)
            # A 1-D scatter over the flattened table is ~1.5x faster on the CPU than
            # index_add_ along dim 0 of the 2-D table.
            # int32 flat indices where they fit: half the memory traffic of int64, ~20 %
            # off this backward on the CPU.
            it = torch.int32 if table.numel() < 2**31 else torch.int64
            ar = torch.arange(f, device=idx.device, dtype=it)
            flat = (idx.reshape(-1, 1).to(it) * f + ar).reshape(-1)
            target = table.grad if ctx.in_place else None
            if target is not None and target.shape == table.shape and target.is_contiguous():
                target.view(-1).index_add_(0, flat, rows)
            else:
                grad_table = torch.zeros_like(table)
                grad_table.view(-1).index_add_(0, flat, rows)
        if ctx.needs_input_grad[2]:
            grad_w = (table[idx] * grad_out[:, None, :]).sum(-1)
        return grad_table, None, grad_w, None, None


_NO_ROWS = torch.zeros(0, dtype=torch.uint8)


class _NativeEncode(torch.autograd.Function):
    """The compiled encode (all levels) with the compiled scatter backward (table only)."""

    @staticmethod
    def forward(ctx, table: Tensor, x: Tensor, grid: HashGrid) -> Tensor:  # noqa: D102
        out, idx, w = grid._native_encode(x, table, save=True)
        ctx.save_for_backward(idx, w)
        ctx.grid = grid
        ctx.table_shape = table.shape
        return out

    @staticmethod
    def backward(ctx, grad_out: Tensor) -> tuple[Tensor | None, None, None]:  # noqa: D102
        idx, w = ctx.saved_tensors
        grid = ctx.grid
        table = grid.table
        target = table.grad if grid.accumulate_in_place else None
        grad_table = None
        if not (target is not None and target.shape == ctx.table_shape
                and target.is_contiguous() and target.dtype == torch.float32):
            target = grad_table = torch.zeros(ctx.table_shape, dtype=torch.float32)
        touched = grid.touched if grid.touched is not None else _NO_ROWS
        grid._ops.scatter(target, grad_out.contiguous().float(), idx, w, touched)
        return grad_table, None, None


class HashGrid(nn.Module):
    """Encode world points by trilinear interpolation of per-level feature tables.

    Level l has cells of edge `cell_size / level_scale**l` metres over the bounds; its
    vertices index a table of `2**log2_table` entries directly when they fit, else through the
    Instant-NGP spatial hash. Points outside the bounds are clamped onto them.
    """

    def __init__(
        self,
        bounds_min: Sequence[float],
        bounds_max: Sequence[float],
        *,
        n_levels: int = 1,
        n_features: int = 8,
        log2_table: int = 19,
        cell_size: float = 0.08,
        level_scale: float = 2.0,
        init_scale: float = 1e-4,
        primes: tuple[int, int, int] = _PRIMES,
        offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        super().__init__()
        if n_levels < 1 or n_features < 1 or cell_size <= 0:
            raise MapperError(
                f"hash grid needs n_levels, n_features >= 1 and cell_size > 0, got "
                f"{n_levels}, {n_features}, {cell_size}"
            )
        if not all(0.0 <= o < 1.0 for o in offset):
            raise MapperError(f"hash grid offsets must lie in [0, 1) cells, got {offset}")
        lo = torch.tensor(bounds_min, dtype=torch.float32)
        hi = torch.tensor(bounds_max, dtype=torch.float32)
        self.primes = tuple(int(p) for p in primes)
        self._primes_i32 = tuple(_as_i32(p) for p in self.primes)
        self.offset = tuple(float(o) for o in offset)
        shifted = any(o > 0 for o in self.offset)
        self.n_levels = n_levels
        self.n_features = n_features
        self.table_size = 2**log2_table
        res = []
        dense = []
        for level in range(n_levels):
            cells = torch.ceil((hi - lo) / (cell_size / level_scale**level)).long().clamp(min=1)
            cells = cells + 1 if shifted else cells  # a shifted lattice needs one more cell
            res.append(cells)
            dense.append(math.prod(int(c) + 1 for c in cells) <= self.table_size)
        self.register_buffer("bounds_min", lo)
        self.register_buffer("extent", hi - lo)
        # Per level: lattice coordinate = (x - lo) * scale + shift (cells), in [0, res].
        self._scale = [
            tuple(float(c) for c in (r - 1 if shifted else r).tolist()) for r in res
        ]
        self._res = [tuple(int(c) for c in r) for r in res]  # cells per axis and level
        self._dense = dense
        self.accumulate_in_place = False
        """Scatter gradients straight into an existing table.grad (set by the trainer)."""
        self.touched: Tensor | None = None
        """(rows,) uint8 on the table's device: the backward sets touched[row] = 1 for every
        table row it writes (the trainer's row-sparse Adam reads and clears it)."""
        self.use_native = True
        """Use the compiled CPU kernels when they are available (else, and off the CPU,
        the torch path)."""
        # The compiled kernels' per-level constants, the same float32 values as forward's.
        self._nat = (
            torch.tensor(self.offset, dtype=torch.float32),
            torch.tensor(self._scale, dtype=torch.float32).reshape(n_levels, 3),
            torch.tensor(self._res, dtype=torch.float32).reshape(n_levels, 3),
            torch.tensor([
                (1, r[0] + 1, (r[0] + 1) * (r[1] + 1)) if d else self._primes_i32
                for r, d in zip(self._res, self._dense, strict=True)
            ], dtype=torch.int32).reshape(n_levels, 3),
            torch.tensor(self._dense, dtype=torch.bool),
        )
        self.table = nn.Parameter(
            torch.empty(n_levels * self.table_size, n_features).uniform_(-init_scale, init_scale)
        )

    @property
    def out_dim(self) -> int:
        """Width of the encoding: n_levels * n_features."""
        return self.n_levels * self.n_features

    def forward(self, x: Tensor) -> Tensor:
        """Encode points.

        Args:
            x: (N, 3) world points, metres.

        Returns:
            (N, n_levels * n_features) features.
        """
        if self.use_native and x.device.type == "cpu" and self._native_ok(x):
            if torch.is_grad_enabled() and self.table.requires_grad:
                return _NativeEncode.apply(self.table, x, self)
            return self._native_encode(x, self.table, save=False)[0]
        return self._torch_forward(x)

    @property
    def _ops(self) -> object | None:
        return _native.ops()

    def _native_ok(self, x: Tensor) -> bool:
        return (
            x.dtype == torch.float32 and self.table.dtype == torch.float32
            and not (torch.is_grad_enabled() and x.requires_grad)
            and self.table.is_contiguous() and self._ops is not None
        )

    def _native_encode(self, x: Tensor, table: Tensor, *, save: bool) -> tuple[Tensor, ...]:
        shift, scale, res, stride, dense = self._nat
        return self._ops.encode(
            x.contiguous(), table.detach(), self.bounds_min, self.extent, shift, scale, res,
            stride, dense, self.table_size, save,
        )

    def _torch_forward(self, x: Tensor) -> Tensor:
        """The plain-torch encoding (any device; differentiable in the points too)."""
        unit = ((x - self.bounds_min) / self.extent).clamp(0.0, 1.0)  # (N, 3)
        n = x.shape[0]
        outs = []
        shift = torch.tensor(self.offset, dtype=x.dtype, device=x.device)
        for level in range(self.n_levels):
            rx, ry, rz = self._res[level]
            res = torch.tensor((rx, ry, rz), dtype=x.dtype, device=x.device)
            scale = torch.tensor(self._scale[level], dtype=x.dtype, device=x.device)
            pos = unit * scale + shift
            base = torch.minimum(pos.floor(), res - 1)
            frac = pos - base  # (N, 3) in [0, 1]
            base = base.int()  # int32 index math: half the memory traffic of int64
            # Per axis the two lattice coordinates (N, 2); the 8 corners come from
            # broadcasting them, x outermost and z innermost.
            two = torch.stack([base, base + 1], dim=-1)  # (N, 3, 2)
            if self._dense[level]:
                strides = (1, rx + 1, (rx + 1) * (ry + 1))
                ax = [two[:, a] * strides[a] for a in range(3)]
                idx = ax[0][:, :, None, None] + ax[1][:, None, :, None] + ax[2][:, None, None, :]
            else:
                ax = [two[:, a] * self._primes_i32[a] for a in range(3)]
                idx = ax[0][:, :, None, None] ^ ax[1][:, None, :, None] ^ ax[2][:, None, None, :]
                idx = idx & (self.table_size - 1)
            wts = torch.stack([1.0 - frac, frac], dim=-1)  # (N, 3, 2)
            w = wts[:, 0, :, None, None] * wts[:, 1, None, :, None] * wts[:, 2, None, None, :]
            outs.append(_WeightedGather.apply(
                self.table, idx.reshape(n, 8) + level * self.table_size, w.reshape(n, 8),
                self.accumulate_in_place, self.touched,
            ))
        return outs[0] if len(outs) == 1 else torch.cat(outs, dim=-1)


__all__ = [
    "HashGrid",
    "member_hash_design",
]
