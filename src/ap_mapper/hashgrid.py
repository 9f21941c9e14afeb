"""Multi-resolution hash-grid encoding (Instant-NGP) in plain torch, trilinear so continuous."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ap_mapper.errors import MapperError

_PRIMES = (1, 2654435761, 805459861)

# Offsets of the 8 corners of a cell, (8, 3) in {0, 1}.
_CORNERS = torch.tensor(
    [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=torch.long
)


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
        ctx, table: Tensor, idx: Tensor, w: Tensor, in_place: bool
    ) -> Tensor:
        ctx.save_for_backward(table, idx, w)
        ctx.in_place = in_place
        return F.embedding_bag(idx, table, per_sample_weights=w, mode="sum")

    @staticmethod
    def backward(  # noqa: D102
        ctx, grad_out: Tensor
    ) -> tuple[Tensor | None, None, Tensor | None, None]:
        table, idx, w = ctx.saved_tensors
        grad_table = grad_w = None
        if ctx.needs_input_grad[0]:
            rows = (grad_out[:, None, :] * w[..., None]).reshape(-1, table.shape[1])
            target = table.grad if ctx.in_place else None
            if target is not None and target.shape == table.shape:
                target.index_add_(0, idx.reshape(-1), rows)
            else:
                grad_table = torch.zeros_like(table).index_add_(0, idx.reshape(-1), rows)
        if ctx.needs_input_grad[2]:
            grad_w = (table[idx] * grad_out[:, None, :]).sum(-1)
        return grad_table, None, grad_w, None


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
    ) -> None:
        super().__init__()
        if n_levels < 1 or n_features < 1 or cell_size <= 0:
            raise MapperError(
                f"hash grid needs n_levels, n_features >= 1 and cell_size > 0, got "
                f"{n_levels}, {n_features}, {cell_size}"
            )
        lo = torch.tensor(bounds_min, dtype=torch.float32)
        hi = torch.tensor(bounds_max, dtype=torch.float32)
        self.n_levels = n_levels
        self.n_features = n_features
        self.table_size = 2**log2_table
        res = []
        dense = []
        for level in range(n_levels):
            cells = torch.ceil((hi - lo) / (cell_size / level_scale**level)).long().clamp(min=1)
            res.append(cells)
            dense.append(math.prod(int(c) + 1 for c in cells) <= self.table_size)
        self.register_buffer("bounds_min", lo)
        self.register_buffer("extent", hi - lo)
        self.register_buffer("_corner_bits", _CORNERS.clone(), persistent=False)
        self._res = [tuple(int(c) for c in r) for r in res]  # cells per axis and level
        self._dense = dense
        self.accumulate_in_place = False
        """Scatter gradients straight into an existing table.grad (set by the trainer)."""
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
        unit = ((x - self.bounds_min) / self.extent).clamp(0.0, 1.0)  # (N, 3)
        cx, cy, cz = (self._corner_bits[:, a] for a in range(3))  # (8,) each
        outs = []
        for level in range(self.n_levels):
            rx, ry, rz = self._res[level]
            res = torch.tensor((rx, ry, rz), dtype=x.dtype, device=x.device)
            pos = unit * res
            base = torch.minimum(pos.floor(), res - 1)
            frac = pos - base  # (N, 3) in [0, 1]
            base = base.long()
            bx, by, bz = base.unbind(-1)
            if self._dense[level]:
                flat = bx + by * (rx + 1) + bz * ((rx + 1) * (ry + 1))
                offsets = cx + cy * (rx + 1) + cz * ((rx + 1) * (ry + 1))
                idx = flat[:, None] + offsets[None, :]
            else:
                hx = torch.stack([bx * _PRIMES[0], (bx + 1) * _PRIMES[0]], dim=-1)
                hy = torch.stack([by * _PRIMES[1], (by + 1) * _PRIMES[1]], dim=-1)
                hz = torch.stack([bz * _PRIMES[2], (bz + 1) * _PRIMES[2]], dim=-1)
                idx = (hx[:, cx] ^ hy[:, cy] ^ hz[:, cz]) % self.table_size
            fx, fy, fz = frac.unbind(-1)
            wx = torch.stack([1 - fx, fx], dim=-1)
            wy = torch.stack([1 - fy, fy], dim=-1)
            wz = torch.stack([1 - fz, fz], dim=-1)
            w = wx[:, cx] * wy[:, cy] * wz[:, cz]  # (N, 8)
            outs.append(_WeightedGather.apply(
                self.table, idx + level * self.table_size, w, self.accumulate_in_place
            ))
        return outs[0] if len(outs) == 1 else torch.cat(outs, dim=-1)
