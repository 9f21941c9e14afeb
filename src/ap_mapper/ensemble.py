"""The bootstrapped ensemble: fields plus their occupancy grids, and rendering of views."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor, nn

from ap_mapper.config import MapperConfig, resolve_device, resolve_precision
from ap_mapper.errors import MapperError
from ap_mapper.field import SemanticField
from ap_mapper.occupancy import OccupancyGrid
from ap_mapper.rendering import (
    Background,
    RayMarch,
    Rays,
    RenderOutput,
    Samples,
    UnknownPrior,
    camera_rays,
    march_and_sample,
    march_rays,
    render_rays,
    sample_rays,
    solid_prior,
)

LockFactory = Callable[[], contextlib.AbstractContextManager]


class Ensemble(nn.Module):
    """Members (one SemanticField per width in cfg.member_widths) and one grid per member."""

    def __init__(self, cfg: MapperConfig, device: str | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.device_name = resolve_device(cfg.device if device is None else device)
        m = len(cfg.member_widths)
        self.members = nn.ModuleList(
            SemanticField(cfg, w, member=k, n_members=m) for k, w in enumerate(cfg.member_widths)
        )
        self.mixed_precision = resolve_precision(cfg.precision, self.device_name)
        """Whether the members' MLPs run under bf16 autocast."""
        for member in self.members:
            member.mixed = self.mixed_precision
            member.encoding.use_native = cfg.native_kernels
        self.grids = nn.ModuleList(
            OccupancyGrid(
                cfg.bounds_min, cfg.bounds_max, cfg.voxel_size, ref_step=cfg.min_step,
                threshold=cfg.occ_threshold, ema_decay=cfg.occ_ema,
            )
            for _ in cfg.member_widths
        )
        for grid in self.grids:
            grid.use_native = cfg.native_kernels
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
        observed: Tensor | None = None,
        information: bool = False,
        unknown: Tensor | None = None,
    ) -> RenderOutput:
        """Render rays with member k (samples placed with its own grid).

        With t_max (training: observed depth + margin) the grid's transmittance is never used;
        otherwise only when cfg.grid_transmittance. `march` (from :meth:`march`) shares the
        grid-independent part of sampling between members.

        `information` (compact inference only) renders the member's predictive distribution
        for the entropies: cfg.render_background and, given the flat observed-voxel mask
        `observed`, cfg.unknown_space in never-observed voxels. Without it the output is the
        field's own composite (point estimates: images, evaluation), as in training.
        `unknown` (from :meth:`unknown_segments` of `march`) spares recomputing it per member.
        """
        cfg = self.cfg
        inference = compact and t_max is None and information
        include = exclude = prior = None
        if inference and cfg.unknown_space != "grid" and (
            observed is not None or unknown is not None
        ):
            if march is None:
                march = self.march(rays)
            if unknown is None:
                unknown = self.unknown_segments(march, observed)
            density = self.prior_density(k)
            if cfg.unknown_space == "field":
                include = unknown
            elif math.isinf(density):
                prior, exclude = solid_prior(march.seg_lo, march.seg_len, unknown)
            else:
                exclude = unknown
                if density > 0:
                    prior = UnknownPrior(march.seg_lo, march.seg_len, unknown, density)
        samples = sample_rays(
            rays, self.grids[k], n_samples=n_samples or cfg.render_samples,
            min_step=cfg.min_step, near=cfg.near, far=cfg.far, generator=generator,
            jitter=jitter, t_max=t_max,
            grid_transmittance=t_max is None and cfg.grid_transmittance, march=march,
            include=include, exclude=exclude,
        )
        background = (
            Background(cfg.far, cfg.background_depth_var)
            if inference and cfg.render_background else None
        )
        return render_rays(
            self.members[k], rays, samples, transmittance_eps=cfg.transmittance_eps,
            compact=compact, background=background, prior=prior, native=cfg.native_kernels,
        )

    def prior_density(self, k: int) -> float:
        """Member k's prior density in never-observed voxels, 1/m (unknown_space 'prior').

        Its opacity across one voxel is k / (M - 1): member 0 sees through unknown space
        (0), the last member finds it solid (math.inf: a wall where unknown space begins),
        the others lie between (one member: transparent).
        """
        m = self.n_members
        alpha = k / (m - 1) if m > 1 else 0.0
        return math.inf if alpha >= 1.0 else -math.log1p(-alpha) / self.cfg.voxel_size

    def _observed_mask(self, observed: Tensor, device: torch.device | str) -> Tensor:
        """The flat observed-voxel mask on `device`, checked against the grids' size."""
        obs = observed.to(device).reshape(-1)
        if obs.numel() != self.grids[0].n_cells:
            raise MapperError(
                f"observed mask has {obs.numel()} voxels, the grids {self.grids[0].n_cells}"
            )
        return obs

    def unknown_segments(self, march: RayMarch, observed: Tensor) -> Tensor:
        """(R, M) bool: march segments that start in a never-observed voxel of the grid.

        Args:
            march: the rays' march.
            observed: (n_cells,) bool observed mask over the members' grid (same shape).
        """
        obs = self._observed_mask(observed, march.idx.device)
        start = march.idx[:, :-1]
        return ~obs[start] & march.inside[:, :-1] & (march.seg_len > 0)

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
        observed: Tensor | None = None,
        information: bool = False,
    ) -> RenderOutput:
        """Render B views with every member.

        Args:
            T_world_cam: (B, 4, 4) or (4, 4) camera poses.
            width: image width, pixels.
            height: image height, pixels.
            K: (3, 3) intrinsics for that resolution.
            view_batch: views per chunk (default cfg.view_batch).
            lock: factory of a context manager held while each chunk reads the parameters.
            observed: (n_cells,) bool mask of observed voxels for cfg.unknown_space (None:
                the members' grids decide everywhere).
            information: render the members' predictive distributions for the entropies
                (background term, unknown-space prior; see :meth:`render_member`) instead of
                the fields' point estimates.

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
            fused = None
            if information:
                with lock():  # the grids are the training thread's too
                    fused = self._fused_information_samples(rays, observed)
            if fused is not None:
                for k, out in enumerate(self._render_fused(rays, *fused, lock)):
                    chunks[k].append(RenderOutput(*(f.cpu() for f in out)))
                continue
            march = self.march(rays)
            unknown = (
                self.unknown_segments(march, observed)
                if information and observed is not None and self.cfg.unknown_space != "grid"
                else None
            )
            for k in range(self.n_members):
                with lock():
                    out = self.render_member(k, rays, compact=True, march=march,
                                             information=information, unknown=unknown)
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

    def _fused_information_samples(
        self, rays: Rays, observed: Tensor | None
    ) -> tuple[list[Samples], Tensor] | None:
        """All members' samples of an information render from one compiled pass, or None.

        It applies with unknown_space 'prior' and an observed mask where every member's prior
        is transparent or solid and the kernel is loaded (:func:`march_and_sample`).
        """
        cfg = self.cfg
        if observed is None or cfg.unknown_space != "prior" or not cfg.native_kernels:
            return None
        densities = [self.prior_density(k) for k in range(self.n_members)]
        if not all(d == 0.0 or math.isinf(d) for d in densities):
            return None
        obs = self._observed_mask(observed, rays.origins.device)
        solid = [math.isinf(d) for d in densities]
        return march_and_sample(
            rays, list(self.grids), obs, solid, n_samples=cfg.render_samples,
            min_step=cfg.min_step, near=cfg.near, far=cfg.far,
            grid_transmittance=cfg.grid_transmittance,
        )

    def _render_fused(
        self, rays: Rays, samples: list[Samples], wall: Tensor, lock: LockFactory
    ) -> list[RenderOutput]:
        """Every member's information render from :meth:`_fused_information_samples`.

        As :meth:`render_member` renders them: the background, a solid member's wall.
        """
        cfg = self.cfg
        background = (Background(cfg.far, cfg.background_depth_var)
                      if cfg.render_background else None)
        none = torch.empty(0)
        outs = []
        for k in range(self.n_members):
            # a solid prior needs only its wall (the segments serve finite priors)
            prior = (UnknownPrior(none, none, none, math.inf, wall)
                     if math.isinf(self.prior_density(k)) else None)
            with lock():
                outs.append(render_rays(
                    self.members[k], rays, samples[k], transmittance_eps=cfg.transmittance_eps,
                    compact=True, background=background, prior=prior,
                    native=cfg.native_kernels,
                ))
        return outs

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


__all__ = [
    "Ensemble",
    "LockFactory",
]
