"""Adam with a row-sparse (lazy) step for the hash tables.

A training step touches 8 corners of a few thousand cells per member: about a tenth of the
2^19 rows of a table. Dense Adam reads and writes all four table-sized arrays (parameter,
gradient, both moments) every step, and zero_grad writes the gradient once more; the lazy
step updates only the rows the backward marked (`HashGrid.touched`) and zeroes only their
gradients. Untouched rows keep their parameters and moments (torch.optim.SparseAdam's
semantics) instead of drifting along their decaying momentum. The bias corrections use the
global step count, as in SparseAdam.

The optimizer is a torch.optim.Adam with the same param groups and the same state layout
(`step`, `exp_avg`, `exp_avg_sq` per parameter), so checkpoints are interchangeable between
the lazy and the dense step.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from torch import Tensor

from ap_mapper import _native
from ap_mapper.errors import MapperError
from ap_mapper.hashgrid import HashGrid


class LazyTableAdam(torch.optim.Adam):
    """torch.optim.Adam whose hash-table parameters take a row-sparse step.

    Args:
        params: param groups as for Adam.
        grids: the hash grids whose `table` parameters step lazily; each gets a `touched`
            mask (and must scatter in place: `accumulate_in_place` is set).
        **kwargs: Adam's options (lr, betas, eps, fused, ...).
    """

    def __init__(self, params: Iterable, grids: Iterable[HashGrid], **kwargs) -> None:
        super().__init__(params, **kwargs)
        self._grids: dict[int, HashGrid] = {}
        for g in grids:
            g.accumulate_in_place = True
            g.touched = torch.zeros(g.table.shape[0], dtype=torch.uint8,
                                    device=g.table.device)
            self._grids[id(g.table)] = g
        self.rows_updated = 0
        """Table rows updated by the last step (all tables)."""

    def _lazy(self, p: Tensor) -> HashGrid | None:
        return self._grids.get(id(p))

    def _group_hyper(self, p: Tensor) -> dict:
        for group in self.param_groups:
            if any(q is p for q in group["params"]):
                return group
        raise KeyError("parameter not in any group")  # pragma: no cover

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        hidden: list[tuple[Tensor, Tensor]] = []
        rows = 0
        for group in self.param_groups:
            for p in group["params"]:
                grid = self._lazy(p)
                if grid is None or p.grad is None:
                    continue
                rows += self._sparse_step(p, grid, group)
                hidden.append((p, p.grad))
                p.grad = None
        try:
            super().step()
        finally:
            for p, g in hidden:
                p.grad = g
        self.rows_updated = rows
        return loss

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Zero the other parameters' gradients; the lazy tables' are zeroed by step()."""
        hidden = []
        for group in self.param_groups:
            for p in group["params"]:
                if self._lazy(p) is not None and p.grad is not None:
                    hidden.append((p, p.grad))
                    p.grad = None
        try:
            super().zero_grad(set_to_none=set_to_none)
        finally:
            for p, g in hidden:
                p.grad = g

    def _sparse_step(self, p: Tensor, grid: HashGrid, group: dict) -> int:
        if group.get("maximize") or group.get("amsgrad") or group.get("weight_decay"):
            raise MapperError(
                "grid_optimizer 'lazy' supports plain Adam only (no maximize, amsgrad or "
                "weight_decay); use grid_optimizer 'dense'"
            )
        state = self.state[p]
        if len(state) == 0:
            fused = bool(group.get("fused")) or bool(group.get("capturable"))
            state["step"] = (
                torch.zeros((), dtype=torch.float32, device=p.device) if fused
                else torch.tensor(0.0, dtype=torch.float32)
            )
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["step"] += 1
        step = float(state["step"])
        lr = float(group["lr"])
        beta1, beta2 = (float(b) for b in group["betas"])
        eps = float(group["eps"])
        bc1 = 1.0 - beta1**step
        bc2s = math.sqrt(1.0 - beta2**step)
        m, v, g, touched = state["exp_avg"], state["exp_avg_sq"], p.grad, grid.touched
        ops = _native.ops() if p.device.type == "cpu" else None
        if (ops is not None and grid.use_native and p.dtype == torch.float32
                and all(t.is_contiguous() for t in (p, g, m, v))):
            return int(ops.sparse_adam(p, g, m, v, touched, lr, beta1, beta2, eps, bc1, bc2s))
        rows = touched.nonzero().squeeze(1)
        if rows.numel():
            gr = g.index_select(0, rows)
            mr = m.index_select(0, rows).lerp_(gr, 1.0 - beta1)
            vr = v.index_select(0, rows).mul_(beta2).addcmul_(gr, gr, value=1.0 - beta2)
            denom = (vr.sqrt() / bc2s).add_(eps)
            pr = p.index_select(0, rows).addcdiv_(mr, denom, value=-lr / bc1)
            m.index_copy_(0, rows, mr)
            v.index_copy_(0, rows, vr)
            p.index_copy_(0, rows, pr)
            g.index_fill_(0, rows, 0.0)
            touched.zero_()
        return int(rows.numel())


__all__ = ["LazyTableAdam"]
