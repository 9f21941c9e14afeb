"""Predictive-information quantities of the ensemble for candidate views.

For each pixel and modality: the entropy of the ensemble mixture (marginal) and the mean of
the members' entropies (conditional); their difference is the mutual information the
planner scores. Colour and depth use Gaussians whose mixture variance follows the law of total
variance (mean of the members' variances + variance of their means); classes are categorical
(entropy of the mean distribution vs mean entropy); occupancy is Bernoulli on the
termination probability (the probability that the ray ends before `far`; the Bernoulli
entropy of its complement, the probability that it reaches `far`, is the same). All entropies
in nats; per-view values are pixel means.

The modality order, the field names and the numpy definition of these entropies (with their
floors) live in ``ap_msgs_py.render_info``, the render-info wire schema shared with the
planner. The formulas are evaluated here again on torch tensors because the renders are
tensors on the training device (possibly a GPU) and an ensemble renders many views a round:
converting to float64 numpy first would copy every member's per-pixel renders to the host.
The constants are the schema's, and test/test_msgs_render_info.py checks that both agree.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from ap_mapper.rendering import RenderOutput
from ap_msgs_py.render_info import (
    BERNOULLI_FLOOR,
    CATEGORICAL_FLOOR,
    LOG_2PI_E,
    MODALITIES,
    entropy_field,
)

__all__ = [
    "MODALITIES",
    "PixelEntropies",
    "ViewInformation",
    "pixel_entropies",
    "floor_pixels",
    "information_floors",
    "observed_view_poses",
    "render_information",
    "view_information",
]


class PixelEntropies(NamedTuple):
    """Per-pixel entropies, each (..., ) over the leading shape of the renders (nats)."""

    rgb_marginal: Tensor
    rgb_conditional: Tensor
    depth_marginal: Tensor
    depth_conditional: Tensor
    semantic_marginal: Tensor
    semantic_conditional: Tensor
    occupancy_marginal: Tensor
    occupancy_conditional: Tensor

    def information(self, modality: str) -> Tensor:
        """(...) marginal minus conditional entropy of a modality per pixel, nats."""
        if modality not in MODALITIES:
            raise ValueError(f"modality must be one of {MODALITIES}, got {modality!r}")
        return getattr(self, entropy_field(modality, "marginal")) - getattr(
            self, entropy_field(modality, "conditional")
        )

    def total_information(self) -> Tensor:
        """(...) unweighted sum over modalities of the predictive information, nats."""
        return sum(self.information(m) for m in MODALITIES)


class ViewInformation(NamedTuple):
    """Per-view entropies (B,) float64 arrays in nats, and optionally per-pixel maps."""

    rgb_marginal: np.ndarray
    rgb_conditional: np.ndarray
    depth_marginal: np.ndarray
    depth_conditional: np.ndarray
    semantic_marginal: np.ndarray
    semantic_conditional: np.ndarray
    occupancy_marginal: np.ndarray
    occupancy_conditional: np.ndarray
    maps: PixelEntropies | None
    """(B, H, W) per-pixel maps when requested, else None."""

    def information(self, modality: str) -> np.ndarray:
        """(B,) marginal minus conditional entropy of a modality (predictive information)."""
        if modality not in MODALITIES:
            raise ValueError(f"modality must be one of {MODALITIES}, got {modality!r}")
        return getattr(self, entropy_field(modality, "marginal")) - getattr(
            self, entropy_field(modality, "conditional")
        )

    def entropies(self) -> tuple[np.ndarray, np.ndarray]:
        """(B, 4) marginal and (B, 4) conditional entropies in :data:`MODALITIES` order."""
        marg = np.stack([getattr(self, entropy_field(m, "marginal")) for m in MODALITIES], -1)
        cond = np.stack([getattr(self, entropy_field(m, "conditional")) for m in MODALITIES], -1)
        return marg, cond


def _gaussian_entropy(var: Tensor) -> Tensor:
    return 0.5 * (LOG_2PI_E + torch.log(var))


def _categorical_entropy(p: Tensor) -> Tensor:
    p = p.clamp(min=CATEGORICAL_FLOOR)
    return -(p * torch.log(p)).sum(dim=-1)


def _bernoulli_entropy(p: Tensor) -> Tensor:
    p = p.clamp(BERNOULLI_FLOOR, 1 - BERNOULLI_FLOOR)
    return -(p * torch.log(p) + (1 - p) * torch.log(1 - p))


def _member_variance(x: Tensor) -> Tensor:
    """Population variance over the leading (member) axis.

    The same value as ``x.var(0, unbiased=False)`` up to rounding; torch's CPU kernel for a
    reduction over a short leading axis is some 50x slower than these two passes.
    """
    return (x - x.mean(0)).square().mean(0)


def pixel_entropies(
    renders: RenderOutput, *, min_rgb_var: float = 1e-4, min_depth_var: float = 1e-4
) -> PixelEntropies:
    """Mixture and mean member entropies per pixel.

    Args:
        renders: RenderOutput with a leading member axis M: rgb (M, ..., 3), depth (M, ...),
            semantic (M, ..., C), rgb_var (M, ..., 3), depth_var (M, ...), opacity (M, ...).
        min_rgb_var: variance floor per colour channel.
        min_depth_var: depth variance floor, m^2.

    Returns:
        PixelEntropies with the leading shape (...) (members reduced).
    """
    rgb_var = renders.rgb_var.float() + min_rgb_var  # (M, ..., 3)
    rgb_mean = renders.rgb.float()
    mix_rgb_var = rgb_var.mean(0) + _member_variance(rgb_mean)
    rgb_m = _gaussian_entropy(mix_rgb_var).sum(-1)
    rgb_c = _gaussian_entropy(rgb_var).sum(-1).mean(0)
    d_var = renders.depth_var.float() + min_depth_var
    d_mean = renders.depth.float()
    mix_d_var = d_var.mean(0) + _member_variance(d_mean)
    depth_m = _gaussian_entropy(mix_d_var)
    depth_c = _gaussian_entropy(d_var).mean(0)
    p = renders.semantic.float()
    sem_m = _categorical_entropy(p.mean(0))
    sem_c = _categorical_entropy(p).mean(0)
    o = renders.opacity.float()
    occ_m = _bernoulli_entropy(o.mean(0))
    occ_c = _bernoulli_entropy(o).mean(0)
    return PixelEntropies(rgb_m, rgb_c, depth_m, depth_c, sem_m, sem_c, occ_m, occ_c)


def floor_pixels(maps: PixelEntropies, floors: Tensor | None) -> PixelEntropies:
    """Count up to ``floors[m]`` nats of each pixel's information as the members' own.

    Per modality and pixel the conditional entropy becomes ``conditional + min(I, floor)``
    (I = marginal - conditional), so what remains as information is ``max(I - floor, 0)``:
    disagreement no larger than the members show on views they were trained on is model
    mismatch, not something a new view would tell. ``floors`` None (or all 0) changes nothing.
    """
    if floors is None:
        return maps
    out = list(maps)
    for i in range(len(MODALITIES)):
        f = float(floors[i])
        if f <= 0:
            continue
        marg, cond = out[2 * i], out[2 * i + 1]
        out[2 * i + 1] = cond + (marg - cond).clamp(max=f)
    return PixelEntropies(*out)


def view_information(
    renders: RenderOutput,
    *,
    keep_maps: bool = False,
    min_rgb_var: float = 1e-4,
    min_depth_var: float = 1e-4,
    floors: Tensor | None = None,
) -> ViewInformation:
    """Per-view entropies from renders of shape (M, B, H, W, ...) (see Ensemble.render_views).

    Args:
        renders: member renders of B views.
        keep_maps: also return the (B, H, W) per-pixel maps.
        min_rgb_var: variance floor per colour channel.
        min_depth_var: depth variance floor, m^2.
        floors: (4,) per-pixel information floors per modality (:func:`floor_pixels`).

    Returns:
        ViewInformation.
    """
    maps = floor_pixels(
        pixel_entropies(renders, min_rgb_var=min_rgb_var, min_depth_var=min_depth_var), floors
    )
    means = [m.flatten(1).mean(dim=1).numpy() for m in maps]
    return ViewInformation(*means, maps=maps if keep_maps else None)


def render_information(
    trainer_or_ensemble: object,
    T_world_cam: np.ndarray,
    width: int,
    height: int,
    K: np.ndarray,
    *,
    keep_maps: bool = False,
    floors: Tensor | None = None,
) -> ViewInformation:
    """Render B poses with every member and compute their entropies, cfg.view_batch at a time.

    The renders are the members' predictive distributions (`render_views(...,
    information=True)`): with cfg.render_background a transparent ray ends in an unknown
    background at `far`, and a Trainer renders never-observed voxels as cfg.unknown_space
    says (an Ensemble alone has no observed grid and leaves them to the members' grids).
    Only per-view numbers (and, with keep_maps, the pixel maps) are kept, so memory stays
    bounded by one chunk of renders however many views are requested.

    Args:
        trainer_or_ensemble: a Trainer (renders under its lock) or an Ensemble.
        T_world_cam: (B, 4, 4) poses.
        width: render width, pixels.
        height: render height, pixels.
        K: (3, 3) intrinsics at that resolution.
        keep_maps: keep per-pixel maps.
        floors: (4,) per-pixel information floors (:func:`information_floors`), applied to
            every view alike; None: none.

    Returns:
        ViewInformation for the B views.
    """
    cfg = trainer_or_ensemble.cfg
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.ndim == 2:
        T = T[None]
    parts: list[ViewInformation] = []
    for b0 in range(0, max(1, T.shape[0]), cfg.view_batch):
        renders = trainer_or_ensemble.render_views(
            T[b0:b0 + cfg.view_batch], width, height, K, information=True
        )
        parts.append(view_information(
            renders, keep_maps=keep_maps, min_rgb_var=cfg.min_rgb_var,
            min_depth_var=cfg.min_depth_var, floors=floors,
        ))
    values = [np.concatenate([getattr(p, f) for p in parts]) for f in ViewInformation._fields[:-1]]
    maps = (
        PixelEntropies(*(torch.cat([p.maps[i] for p in parts]) for i in range(8)))
        if keep_maps else None
    )
    return ViewInformation(*values, maps=maps)


def observed_view_poses(trainer_or_snapshot: object, n: int) -> np.ndarray | None:
    """(<= n, 4, 4) poses of stored keyframes, evenly spread over the store (oldest first).

    Views the members were trained on: what they show there is the floor of disagreement
    on observed space. A Trainer's own keyframes, a snapshot's trainer's; None for an
    Ensemble alone or when there are none.
    """
    store = getattr(trainer_or_snapshot, "keyframes", None)
    if store is None:
        store = getattr(getattr(trainer_or_snapshot, "trainer", None), "keyframes", None)
    if store is None or n < 1:
        return None
    return store.spread_poses(n)


def information_floors(
    trainer_or_snapshot: object,
    width: int,
    height: int,
    K: np.ndarray,
    poses: np.ndarray | None = None,
) -> Tensor | None:
    """(4,) per-pixel floors, one per modality, for :func:`floor_pixels`.

    Each is the cfg.pixel_floor_quantile of the modality's per-pixel information over
    cfg.floor_views observed views, rendered like the request (same model, size and
    intrinsics). None when the quantile is 0 (off) or there is no observed view yet
    (``poses`` default: :func:`observed_view_poses`).
    """
    cfg = trainer_or_snapshot.cfg
    q = float(getattr(cfg, "pixel_floor_quantile", 0.0))
    if q <= 0:
        return None
    if poses is None:
        poses = observed_view_poses(trainer_or_snapshot, int(cfg.floor_views))
    if poses is None or len(poses) == 0:
        return None
    ref = render_information(trainer_or_snapshot, poses, width, height, K, keep_maps=True)
    per_pixel = torch.stack([ref.maps.information(m).reshape(-1) for m in MODALITIES])
    return torch.quantile(per_pixel.float(), q, dim=1).clamp(min=0.0)
