"""The bootstrapped ensemble: fields plus their occupancy grids, and rendering of views."""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor, nn

from ap_mapper.config import MapperConfig, resolve_device, resolve_precision
from ap_mapper.errors import MapperError
from ap_mapper.field import SemanticField
from ap_mapper.occupancy import OccupancyGrid
from ap_mapper.rendering import (
    RayMarch,
    Rays,
    RenderOutput,
    camera_rays,
    march_rays,
    render_rays,
    sample_rays,
)

LockFactory = Callable[[], contextlib.AbstractContextManager]


class Ensemble(nn.Module):
    """Members (one SemanticField per width in cfg.member_widths) and one grid per member."""

    def __init__(self, cfg: MapperConfig, device: str | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.device_name = resolve_device(cfg.device if device is None else device)
        self.members = nn.ModuleList(SemanticField(cfg, w) for w in cfg.member_widths)
        self.mixed_precision = resolve_precision(cfg.precision, self.device_name)
        """Whether the members' MLPs run under bf16 autocast."""
        for member in self.members:
            member.mixed = self.mixed_precision
        self.grids = nn.ModuleList(
            OccupancyGrid(
                cfg.bounds_min, cfg.bounds_max, cfg.voxel_size, ref_step=cfg.min_step,
                threshold=cfg.occ_threshold, ema_decay=cfg.occ_ema,
            )
            for _ in cfg.member_widths
        )
        self.to(self.device_name)

    @property
    def n_members(self) -> int:
        """Number of members."""
        return len(self.members)

    def render_member(
        self,
        k: int,
        rays: Rays,
        *,
        n_samples: int | None = None,
        compact: bool = True,
        jitter: bool = False,
        generator: torch.Generator | None = None,
        t_max: torch.Tensor | None = None,
        march: RayMarch | None = None,
    ) -> RenderOutput:
        """Render rays with member k (samples placed with its own grid).

        With t_max (training: observed depth + margin) the grid's transmittance is never used;
        otherwise only when cfg.grid_transmittance. `march` (from :meth:`march`) shares the
        grid-independent part of sampling between members.
        """
        cfg = self.cfg
        samples = sample_rays(
            rays, self.grids[k], n_samples=n_samples or cfg.render_samples,
            min_step=cfg.min_step, near=cfg.near, far=cfg.far, generator=generator,
            jitter=jitter, t_max=t_max,
            grid_transmittance=t_max is None and cfg.grid_transmittance, march=march,
        )
        return render_rays(
            self.members[k], rays, samples, transmittance_eps=cfg.transmittance_eps,
            compact=compact,
        )

    def march(self, rays: Rays) -> RayMarch:
        """The members' common ray march for rendering (all grids have one shape)."""
        return march_rays(rays, self.grids[0], near=self.cfg.near, far=self.cfg.far)

    @torch.no_grad()
    def render_views(
        self,
        T_world_cam: np.ndarray | Tensor,
        width: int,
        height: int,
        K: np.ndarray,
        *,
        view_batch: int | None = None,
        lock: LockFactory | None = None,
    ) -> RenderOutput:
        """Render B views with every member.

        Args:
            T_world_cam: (B, 4, 4) or (4, 4) camera poses.
            width: image width, pixels.
            height: image height, pixels.
            K: (3, 3) intrinsics for that resolution.
            view_batch: views per chunk (default cfg.view_batch).
            lock: factory of a context manager held while each chunk reads the parameters.

        Returns:
            RenderOutput whose fields have leading shape (M, B, H, W) (members, views, rows,
            columns), on the CPU.
        """
        T = torch.as_tensor(np.asarray(T_world_cam, dtype=np.float32))
        if T.dim() == 2:
            T = T[None]
        if T.dim() != 3 or T.shape[1:] != (4, 4) or T.shape[0] == 0:
            raise MapperError(f"render_views needs (B, 4, 4) poses, got {tuple(T.shape)}")
        if not torch.isfinite(T).all():
            raise MapperError("render_views got non-finite poses")
        # Views per chunk: at most view_batch, and about 32k rays (bounds the sampler's memory).
        vb = max(1, min(view_batch or self.cfg.view_batch, 32768 // (width * height)))
        lock = lock or contextlib.nullcontext
        chunks: list[list[RenderOutput]] = [[] for _ in range(self.n_members)]
        for b0 in range(0, T.shape[0], vb):
            rays = camera_rays(width, height, K, T[b0:b0 + vb], device=self.device_name)
            march = self.march(rays)
            for k in range(self.n_members):
                with lock():
                    out = self.render_member(k, rays, compact=True, march=march)
                chunks[k].append(RenderOutput(*(f.cpu() for f in out)))
        b = T.shape[0]
        fields = []
        for i in range(len(RenderOutput._fields)):
            per_member = [
                torch.cat([c[i] for c in chunks[k]], dim=0) for k in range(self.n_members)
            ]
            stacked = torch.stack(per_member, dim=0)
            fields.append(stacked.reshape(self.n_members, b, height, width, *stacked.shape[2:]))
        return RenderOutput(*fields)

    @torch.no_grad()
    def density_at(self, x: Tensor, chunk: int = 65536) -> Tensor:
        """(M, N) density of every member at (N, 3) points, 1/m (on the CPU)."""
        x = x.to(self.device_name, torch.float32)
        out = []
        for member in self.members:
            parts = [member.density(x[i:i + chunk])[0] for i in range(0, x.shape[0], chunk)]
            out.append(torch.cat(parts).cpu() if parts else torch.zeros(0))
        return torch.stack(out)

    @torch.no_grad()
    def class_at(self, x: Tensor, chunk: int = 65536) -> Tensor:
        """(N,) class id of the ensemble-mean class probabilities at (N, 3) points."""
        x = x.to(self.device_name, torch.float32)
        total = torch.zeros(x.shape[0], self.cfg.num_classes)
        for member in self.members:
            for i in range(0, x.shape[0], chunk):
                _, geo = member.density(x[i:i + chunk])
                d = torch.zeros_like(x[i:i + chunk])
                d[:, 2] = 1.0
                _, logits = member.heads(geo, d)
                total[i:i + chunk] += torch.softmax(logits, dim=-1).cpu()
        return total.argmax(dim=-1)
