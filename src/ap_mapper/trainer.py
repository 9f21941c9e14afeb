"""Online training of the ensemble: frames in, Adam steps on recent/past ray batches."""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from ap_mapper.config import MapperConfig
from ap_mapper.ensemble import Ensemble
from ap_mapper.errors import MapperError
from ap_mapper.freespace import VoxelState, planning_voxels
from ap_mapper.keyframes import Frame, KeyframeStore, RayBatch, downsample_frame
from ap_mapper.occupancy import ObservedGrid
from ap_mapper.optim import LazyTableAdam
from ap_mapper.rendering import RenderOutput, pixel_rays


class StepStats(NamedTuple):
    """Losses of one training step (sums over members)."""

    step: int
    """Steps done after this one."""
    loss: float
    """Weighted total loss."""
    rgb: float
    """Mean L1 colour error."""
    depth: float
    """Mean L1 depth error on valid pixels, metres."""
    semantic: float
    """Mean class cross-entropy, nats."""


class Trainer:
    """Owns the ensemble, the observed grid, the keyframes and the optimiser.

    Thread model: one thread calls `step()` repeatedly, others call `add_frame()` and the
    `render_*` methods. Parameter writes (optimiser step, grid update) and each render chunk
    hold `self.lock`; forward/backward passes of training do not.
    """

    def __init__(self, cfg: MapperConfig, device: str | None = None) -> None:
        self.cfg = cfg
        torch.manual_seed(cfg.seed)
        self.ensemble = Ensemble(cfg, device)
        self.device = self.ensemble.device_name
        self.observed = ObservedGrid(cfg.bounds_min, cfg.bounds_max, cfg.voxel_size)
        self.observed.use_native = cfg.native_kernels
        self.keyframes = KeyframeStore(
            cfg.max_keyframes, cfg.train_width, cfg.train_height, cfg.num_classes,
            n_members=self.ensemble.n_members, recent_frames=cfg.recent_frames,
            recent_fraction=cfg.recent_fraction, seed=cfg.seed, bootstrap=cfg.bootstrap,
        )
        tables = [m.encoding.table for m in self.ensemble.members]
        others = [
            p for m in self.ensemble.members for n, p in m.named_parameters()
            if not n.startswith("encoding.")
        ]
        for m in self.ensemble.members:
            m.encoding.accumulate_in_place = True
        groups = [{"params": tables, "lr": cfg.lr_grid}, {"params": others, "lr": cfg.lr_mlp}]
        adam = {"betas": (0.9, 0.99), "eps": 1e-15, "fused": True}
        self.optimizer = (
            LazyTableAdam(groups, [m.encoding for m in self.ensemble.members], **adam)
            if cfg.grid_optimizer == "lazy" else torch.optim.Adam(groups, **adam)
        )
        self.lock = threading.RLock()
        self._obs_lock = threading.Lock()
        self._closed: tuple[int, torch.Tensor] | None = None
        """(closing radius, closed observed mask), reset when frames are integrated."""
        self.steps = 0
        self.frames = 0
        self.steps_at_last_frame = 0
        self._ingest_lock = threading.Lock()
        """Held while a frame is integrated and while a checkpoint is taken, so a checkpoint
        holds either all of a frame (keyframe, observed voxels, stamp, counter) or none."""
        self._frame_stamps = np.zeros(0, np.int64)
        self._n_stamps = 0
        self.last_stats = StepStats(0, float("nan"), float("nan"), float("nan"), float("nan"))
        self._rng = np.random.default_rng(cfg.seed)
        self._gen = torch.Generator(device=self.device)
        self._gen.manual_seed(cfg.seed)

    # ------------------------------------------------------------------ ingestion
    def add_frame(self, frame: Frame, stamp_ns: int | None = None) -> int:
        """Downsample a frame to training resolution, store it, mark observed voxels.

        Args:
            frame: the observation.
            stamp_ns: its header stamp, integer nanoseconds; kept in :attr:`frame_stamps`
                (and in checkpoints) so a resumed run knows which recorded frames it holds.

        Returns:
            The keyframe slot.

        Raises:
            MapperError: on inconsistent sizes, non-finite poses or bad intrinsics.
        """
        small = downsample_frame(frame, self.cfg.train_width, self.cfg.train_height)
        with self._ingest_lock:
            slot = self.keyframes.add(small)
            self._integrate_observed(small)
            if stamp_ns is not None:
                self._append_stamp(int(stamp_ns))
            # Not under self.lock: a render holds it for seconds, and ingestion must not wait
            # for renders (benchmarks/bench_load.py); checkpoints take _ingest_lock instead.
            self.frames += 1
            self.steps_at_last_frame = self.steps
        return slot

    def _append_stamp(self, stamp_ns: int) -> None:
        if self._n_stamps == len(self._frame_stamps):
            grown = np.zeros(max(64, 2 * self._n_stamps), np.int64)
            grown[: self._n_stamps] = self._frame_stamps[: self._n_stamps]
            self._frame_stamps = grown
        self._frame_stamps[self._n_stamps] = stamp_ns
        self._n_stamps += 1

    @property
    def frame_stamps(self) -> np.ndarray:
        """(N,) int64 stamps (ns) of the integrated frames that had one, in arrival order.

        8 bytes a frame: about 0.2 MB an hour at 8 Hz.
        """
        return self._frame_stamps[: self._n_stamps].copy()

    def set_frame_stamps(self, stamps: np.ndarray) -> None:
        """Replace :attr:`frame_stamps` (restoring a checkpoint)."""
        stamps = np.asarray(stamps, np.int64).reshape(-1)
        self._frame_stamps, self._n_stamps = stamps.copy(), len(stamps)

    def _integrate_observed(self, frame: Frame) -> None:
        s = self.cfg.observed_stride
        h, w = frame.depth.shape
        vv, uu = np.meshgrid(np.arange(0, h, s), np.arange(0, w, s), indexing="ij")
        u = torch.as_tensor(uu.reshape(-1))
        v = torch.as_tensor(vv.reshape(-1))
        d = torch.as_tensor(frame.depth[vv, uu].reshape(-1).astype(np.float32))
        keep = ~torch.isnan(d) & (d > 0)
        rays = pixel_rays(u[keep], v[keep], frame.K, frame.T_world_cam)
        d = d[keep]
        rng = torch.where(torch.isfinite(d), d, torch.full_like(d, np.inf)) / rays.z_scale
        max_r = self.cfg.max_depth
        hit = torch.isfinite(rng) & (rng <= max_r)
        rng = torch.clamp(torch.nan_to_num(rng, posinf=max_r), max=max_r)
        with self._obs_lock:
            self.observed.integrate(rays.origins, rays.directions, rng, hit)
            self._closed = None

    def observed_mask(self) -> torch.Tensor:
        """(X, Y, Z) bool copy of the observed-voxel mask."""
        with self._obs_lock:
            return self.observed.grid().clone()

    def planning_voxels(self) -> VoxelState:
        """The planner's 3-D map now: :func:`ap_mapper.freespace.planning_voxels`.

        With this trainer's grids, observation evidence and config; the grids are copied under
        the lock, the map is composed outside it.
        """
        cfg = self.cfg
        with self.lock:
            solid = [g.solid(cfg.free_alpha).cpu().clone() for g in self.ensemble.grids]
            hits = self.observed.hits.reshape(self.observed.shape).cpu().clone()
            passes = self.observed.passes.reshape(self.observed.shape).cpu().clone()
        return planning_voxels(
            solid, hits, passes, self.observed_mask(), self.observed.bounds_min.tolist(),
            cfg.voxel_size, hit_occupied=cfg.hit_occupied, free_passes=cfg.free_passes,
            unconfirmed_unknown=cfg.unconfirmed_unknown,
        )

    # ------------------------------------------------------------------ training
    def _member_loss(
        self, k: int, batch: RayBatch
    ) -> tuple[torch.Tensor, tuple[float, float, float]]:
        cfg, dev = self.cfg, self.device
        u = torch.as_tensor(batch.u, device=dev)
        v = torch.as_tensor(batch.v, device=dev)
        rays = pixel_rays(u, v, batch.K, torch.as_tensor(batch.T_world_cam, device=dev))
        depth_t = torch.as_tensor(batch.depth, device=dev)
        # Depth-guided range: free space up to the observed surface plus two voxels.
        t_max = torch.where(
            torch.isfinite(depth_t) & (depth_t > 0),
            depth_t / rays.z_scale + 2.0 * cfg.voxel_size,
            torch.full_like(depth_t, cfg.far),
        )
        out = self.ensemble.render_member(
            k, rays, n_samples=cfg.train_samples, compact=False, jitter=True,
            generator=self._gen, t_max=t_max,
        )
        rgb_t = torch.as_tensor(batch.rgb, device=dev)
        sem_t = torch.as_tensor(batch.semantic, device=dev)
        rgb_l = (out.rgb - rgb_t).abs().mean()
        valid = torch.isfinite(depth_t) & (depth_t > 0)
        zero = rgb_l.new_zeros(())
        depth_l = (out.depth - depth_t)[valid].abs().mean() if valid.any() else zero
        sem_valid = sem_t >= 0
        sem_l = (
            F.nll_loss(torch.log(out.semantic[sem_valid].clamp(min=1e-8)), sem_t[sem_valid])
            if sem_valid.any() else zero
        )
        loss = cfg.loss_rgb * rgb_l + cfg.loss_depth * depth_l + cfg.loss_semantic * sem_l
        return loss, (float(rgb_l.detach()), float(depth_l.detach()), float(sem_l.detach()))

    def step(self) -> StepStats:
        """One Adam step of every member on its own bootstrapped ray batch.

        Raises:
            MapperError: when there are no keyframes yet.
        """
        cfg = self.cfg
        batches = [
            self.keyframes.sample(k, cfg.train_rays, self._rng)
            for k in range(self.ensemble.n_members)
        ]
        total = None
        parts = np.zeros(3)
        for k, batch in enumerate(batches):
            loss, p = self._member_loss(k, batch)
            total = loss if total is None else total + loss
            parts += p
        assert total is not None
        total.backward()
        with self.lock:
            self.optimizer.step()
            self.optimizer.zero_grad(set_to_none=False)
            self.steps += 1
            step = self.steps
        if step % cfg.occ_update_every == 0 or step == 1:
            self.update_grids(warmup=step <= cfg.occ_warmup_steps)
        self.last_stats = StepStats(step, float(total.detach()), *map(float, parts))
        return self.last_stats

    def update_grids(self, *, warmup: bool = False) -> None:
        """Refresh every member's occupancy grid from its density (nerfacc-style EMA)."""
        with self.lock:
            for member, grid in zip(self.ensemble.members, self.ensemble.grids, strict=True):
                grid.update(
                    lambda x, m=member: m.density(x)[0], warmup=warmup,
                    n_cells=self.cfg.occ_update_cells, generator=self._gen,
                )

    def train(self, n_steps: int) -> StepStats:
        """Run n_steps training steps; returns the last step's stats."""
        for _ in range(n_steps):
            self.step()
        return self.last_stats

    # ------------------------------------------------------------------ rendering
    def render_views(
        self, T_world_cam: np.ndarray, width: int, height: int, K: np.ndarray,
        *, information: bool = False,
    ) -> RenderOutput:
        """Render views with all members, holding the lock per chunk (see Ensemble).

        Default: the fields' point estimates (images, evaluation). `information`: the
        members' predictive distributions for the entropies, with cfg.render_background and
        never-observed voxels (a snapshot of the observed grid, closed by
        cfg.unknown_closing) rendered as cfg.unknown_space says.
        """
        observed = self.information_observed() if information else None
        return self.ensemble.render_views(
            T_world_cam, width, height, K, lock=lambda: self.lock, observed=observed,
            information=information,
        )

    def information_observed(self) -> torch.Tensor | None:
        """The observed mask the information renders use (closed by cfg.unknown_closing).

        None with cfg.unknown_space 'grid'. The tensor is never written afterwards (a new
        one replaces it when frames are integrated), so a caller may keep it as a snapshot.
        """
        if self.cfg.unknown_space == "grid":
            return None
        with self._obs_lock:
            key = self.cfg.unknown_closing
            if self._closed is None or self._closed[0] != key:
                self._closed = (key, self.observed.closed(key))
            return self._closed[1]

    def steps_since_last_frame(self) -> int:
        """Training steps since the newest frame arrived."""
        return self.steps - self.steps_at_last_frame

    def require_frames(self) -> None:
        """Raise MapperError when nothing was observed yet."""
        if len(self.keyframes) == 0:
            raise MapperError("the mapper has no keyframes yet")


__all__ = [
    "StepStats",
    "Trainer",
]
