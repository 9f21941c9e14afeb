"""Stateless ray generation, occupancy-skipping sampling and volume rendering (nerfacc style).

Shapes: R rays, S samples per ray (fixed, padded: invalid samples carry no weight), C classes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
import torch
from torch import Tensor

from ap_mapper import _native
from ap_mapper.errors import MapperError
from ap_mapper.occupancy import OccupancyGrid, VoxelIndexer

_COARSE_EPS = 1e-4


class Field(Protocol):
    """What the renderer needs from a field (see ap_mapper.field.SemanticField)."""

    num_classes: int

    def density(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """(N, 3) points -> density (N,) and geometry features (N, G)."""

    def heads(self, geo: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        """Geometry features (N, G), directions (N, 3) -> rgb (N, 3), logits (N, C)."""


class Rays(NamedTuple):
    """A bundle of R rays in `map`."""

    origins: Tensor
    """(R, 3) ray origins, metres."""
    directions: Tensor
    """(R, 3) unit directions."""
    z_scale: Tensor
    """(R,) optical-axis depth per metre along the ray (depth = t * z_scale)."""


class Samples(NamedTuple):
    """S samples on each of R rays."""

    t: Tensor
    """(R, S) distance of each sample from the origin, metres."""
    delta: Tensor
    """(R, S) length of the interval each sample represents, metres."""
    valid: Tensor
    """(R, S) bool; padding samples are False."""


class RenderOutput(NamedTuple):
    """Per-ray results of volume rendering."""

    rgb: Tensor
    """(R, 3) expected colour sum_i w_i c_i (black background)."""
    depth: Tensor
    """(R,) expected depth along the optical axis sum_i w_i d_i, metres (REP 118)."""
    semantic: Tensor
    """(R, C) class probabilities (accumulated sum_i w_i p_i, normalized by the opacity)."""
    rgb_var: Tensor
    """(R, 3) colour variance along the ray sum_i w_i (c_i - rgb)^2 (per channel)."""
    depth_var: Tensor
    """(R,) depth variance along the ray sum_i w_i (d_i - depth)^2, m^2."""
    opacity: Tensor
    """(R,) termination probability sum_i w_i in [0, 1]."""


UNKNOWN_RGB = 0.5
"""Mean colour of an unknown observation (uniform on [0, 1] per channel)."""
UNKNOWN_RGB_VAR = 1.0 / 12.0
"""Its variance per channel."""


class Background(NamedTuple):
    """What a ray observes past `far` when the field leaves transmittance (render time)."""

    t: float
    """Distance along the ray of the background, metres (the far limit)."""
    depth_var: float
    """Variance of its depth, m^2."""


class UnknownPrior(NamedTuple):
    """A member's prior on never-observed voxels, over the segments of a :class:`RayMarch`.

    Its density replaces the field's in never-observed segments (which are then not
    sampled); what terminates there has an unknown colour and class (uniform). An infinite
    density is a wall at the entry of the first unknown segment (`wall`).
    """

    seg_lo: Tensor
    """(R, M) start distance of each march segment, metres."""
    seg_len: Tensor
    """(R, M) length of each segment, metres."""
    unknown: Tensor
    """(R, M) bool: the segment lies in a never-observed voxel."""
    density: float
    """The member's prior density there, 1/m (> 0; math.inf: solid)."""
    wall: Tensor | None = None
    """(R,) with a solid prior: distance of the first unknown segment (inf: none), metres."""


def solid_prior(seg_lo: Tensor, seg_len: Tensor, unknown: Tensor) -> tuple[UnknownPrior, Tensor]:
    """A solid prior and the segments not to sample: the unknown ones and all behind the wall.

    Returns:
        The prior and the (R, M) bool exclude mask for :func:`sample_rays`.
    """
    has = unknown.any(dim=1)
    first = unknown.to(torch.uint8).argmax(dim=1)
    wall = torch.where(has, seg_lo.gather(1, first[:, None])[:, 0],
                       torch.full_like(seg_lo[:, 0], math.inf))
    exclude = unknown | (seg_lo >= wall[:, None])
    return UnknownPrior(seg_lo, seg_len, unknown, math.inf, wall), exclude


def _as_tensor(a: np.ndarray | Tensor, device: torch.device | str) -> Tensor:
    if isinstance(a, Tensor):
        return a.to(device=device, dtype=torch.float32)
    return torch.as_tensor(np.asarray(a, dtype=np.float32), device=device)


def pixel_rays(
    u: Tensor, v: Tensor, K: np.ndarray | Tensor, T_world_cam: np.ndarray | Tensor
) -> Rays:
    """Rays through pixel centres (INTERFACES.md convention).

    The float32 torch twin of ``ap_msgs_py.camera.pixel_rays`` (same formula, on the rays'
    device), normalised; test/test_msgs_camera.py checks that the two agree.

    Args:
        u: (R,) pixel columns (float or int).
        v: (R,) pixel rows.
        K: (3, 3) or (R, 3, 3) intrinsics.
        T_world_cam: (4, 4) or (R, 4, 4) optical-frame poses in `map`.

    Returns:
        The rays, on u's device.
    """
    dev = u.device
    K = _as_tensor(K, dev)
    T = _as_tensor(T_world_cam, dev)
    fx, fy, cx, cy = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    d_cam = torch.stack(
        [(u.float() + 0.5 - cx) / fx, (v.float() + 0.5 - cy) / fy, torch.ones_like(u.float())],
        dim=-1,
    )  # (R, 3)
    norm = d_cam.norm(dim=-1)
    rot = T[..., :3, :3]
    d_world = (rot @ (d_cam / norm[:, None])[..., None]).squeeze(-1) if rot.dim() == 3 else (
        d_cam / norm[:, None]
    ) @ rot.T
    origins = T[..., :3, 3].expand(u.shape[0], 3) if T.dim() == 2 else T[:, :3, 3]
    return Rays(origins.contiguous(), d_world.contiguous(), 1.0 / norm)


def camera_rays(
    width: int, height: int, K: np.ndarray | Tensor, T_world_cam: np.ndarray | Tensor,
    device: torch.device | str = "cpu",
) -> Rays:
    """All pixel rays of B views, ordered (B, H, W) row-major.

    Args:
        width: image width, pixels.
        height: image height, pixels.
        K: (3, 3) intrinsics.
        T_world_cam: (4, 4) or (B, 4, 4) poses.
        device: torch device of the rays.

    Returns:
        Rays with R = B * H * W.
    """
    T = _as_tensor(T_world_cam, device)
    if T.dim() == 2:
        T = T[None]
    if T.shape[-2:] != (4, 4):
        raise MapperError(f"T_world_cam must be (4, 4) or (B, 4, 4), got {tuple(T.shape)}")
    b = T.shape[0]
    vv, uu = torch.meshgrid(
        torch.arange(height, device=device), torch.arange(width, device=device), indexing="ij"
    )
    u = uu.reshape(1, -1).expand(b, -1).reshape(-1)
    v = vv.reshape(1, -1).expand(b, -1).reshape(-1)
    poses = T[:, None].expand(b, height * width, 4, 4).reshape(-1, 4, 4)
    return pixel_rays(u, v, K, poses)


def ray_aabb(rays: Rays, lo: Tensor, hi: Tensor, near: float, far: float) -> tuple[Tensor, Tensor]:
    """Entry and exit distances of rays in the box [lo, hi], clipped to [near, far].

    Returns:
        t0, t1 (R,) metres; t1 <= t0 where a ray misses the box.
    """
    inv = 1.0 / torch.where(
        rays.directions.abs() < 1e-9, torch.full_like(rays.directions, 1e-9), rays.directions
    )
    ta = (lo - rays.origins) * inv
    tb = (hi - rays.origins) * inv
    t0 = torch.minimum(ta, tb).amax(dim=-1).clamp(min=near)
    t1 = torch.maximum(ta, tb).amin(dim=-1).clamp(max=far)
    return t0, t1


class RayMarch(NamedTuple):
    """The grid-independent part of sampling: rays cut into half-voxel segments.

    Every member's grid has the same shape, so one march serves all members of an ensemble.
    """

    t0: Tensor
    """(R,) entry distance into the box, metres."""
    seg_lo: Tensor
    """(R, M) start distance of each segment, metres."""
    seg_len: Tensor
    """(R, M) length of each segment inside [t0, t1], metres (0 past the exit)."""
    idx: Tensor
    """(R, M + 1) flat voxel index of the segment end points."""
    inside: Tensor
    """(R, M + 1) whether each end point lies in the grid."""


def _march_length(t0: Tensor, t1: Tensor, cs: float) -> int:
    """Segments per ray of a march: the longest ray's, rounded up to a multiple of 8."""
    span = float((t1 - t0).max()) if t0.numel() else 0.0
    return max(8, -(-(int(math.ceil(max(span, 0.0) / cs)) + 1) // 8) * 8)


def march_rays(
    rays: Rays,
    grid: VoxelIndexer,
    *,
    near: float,
    far: float,
    t_max: Tensor | None = None,
) -> RayMarch:
    """Cut rays into half-voxel segments between the box entry and exit (or t_max).

    The number of segments M is that of the longest ray, rounded up to a multiple of 8 so
    the shapes of consecutive calls rarely change.

    Args:
        rays: R rays.
        grid: any grid with the shape of the members' grids.
        near: near distance, metres.
        far: far limit, metres.
        t_max: (R,) optional per-ray limit on the distance, metres.

    Returns:
        The RayMarch.
    """
    dev = rays.origins.device
    t0, t1 = ray_aabb(rays, grid.bounds_min, grid.bounds_max, near, far)
    if t_max is not None:
        t1 = torch.minimum(t1, t_max)
    cs = grid.voxel_size * 0.5
    m = _march_length(t0, t1, cs)
    edges = t0[:, None] + torch.arange(m + 1, device=dev, dtype=t0.dtype)[None] * cs  # (R, M+1)
    seg_lo = edges[:, :-1]
    seg_len = (torch.minimum(edges[:, 1:], t1[:, None]) - seg_lo).clamp(min=0.0)  # (R, M)
    # A segment spans at most two voxels: those of its end points (clipped to the ray's exit).
    ends = torch.minimum(edges, t1[:, None])
    idx, inside = grid.ray_index(rays.origins, rays.directions, ends)  # (R, M+1)
    return RayMarch(t0, seg_lo, seg_len, idx, inside)


def sample_rays(
    rays: Rays,
    grid: OccupancyGrid,
    *,
    n_samples: int,
    min_step: float,
    near: float,
    far: float,
    generator: torch.Generator | None = None,
    jitter: bool = False,
    t_max: Tensor | None = None,
    grid_transmittance: bool = True,
    march: RayMarch | None = None,
    include: Tensor | None = None,
    exclude: Tensor | None = None,
) -> Samples:
    """Place a fixed number of samples per ray in the occupied part of the ray.

    A coarse march at half the voxel size finds the occupied stretches (and, with
    grid_transmittance, stops where the grid's density estimate makes the ray opaque); the
    n_samples fine samples are spread uniformly over that active length with spacing
    max(min_step, active_length / n_samples). Samples past the active length are padding
    (valid=False). Training passes t_max (observed depth plus a margin) and no grid
    transmittance: sampling must not follow the model's own density there, or an early
    over-estimate truncates rays before the true surface and the depth loss feeds it back.
    Without jitter on the CPU a compiled kernel places the samples when it is loaded (the
    same results, bit for bit).

    Args:
        rays: R rays.
        grid: the member's occupancy grid.
        n_samples: S, samples per ray.
        min_step: smallest spacing, metres.
        near: near distance, metres.
        far: far limit, metres.
        generator: random generator for jitter.
        jitter: stratified random offsets (training) instead of interval midpoints.
        t_max: (R,) optional per-ray limit on the distance, metres.
        grid_transmittance: stop at the grid's opaque point (rendering).
        march: a precomputed :func:`march_rays` of these rays (then near, far and t_max are
            not used again); lets the members of an ensemble share it.
        include: (R, M) bool march segments sampled whatever the grid says.
        exclude: (R, M) bool march segments never sampled (they take precedence).

    Returns:
        Samples with shapes (R, S).
    """
    dev = rays.origins.device
    r = rays.origins.shape[0]
    if march is None:
        march = march_rays(rays, grid, near=near, far=far, t_max=t_max)
    t0, seg_lo, seg_len, idx, inside = march
    m = seg_lo.shape[1]
    ops = (_native.ops() if grid.use_native and dev.type == "cpu" and not jitter
           and seg_lo.dtype == torch.float32 else None)
    if ops is not None:
        # one pass per ray, bit-identical to the passes below
        empty = torch.empty(0, dtype=torch.bool)
        t, delta, valid = ops.sample_march(
            t0.contiguous(), seg_lo.contiguous(), seg_len.contiguous(), idx.contiguous(),
            inside.contiguous(), grid.binary.contiguous(),
            grid.density.contiguous() if grid_transmittance else torch.empty(0),
            empty if include is None else include.contiguous(),
            empty if exclude is None else exclude.contiguous(),
            n_samples, float(min_step), bool(grid_transmittance), -math.log(_COARSE_EPS),
        )
        return Samples(t, delta, valid)
    occ_e = grid.binary[idx] & inside
    occ = occ_e[:, :-1] | occ_e[:, 1:]
    if include is not None:
        occ = occ | include
    if exclude is not None:
        occ = occ & ~exclude
    occ = occ & (seg_len > 0)
    if grid_transmittance:
        dens_e = torch.where(occ_e, grid.density[idx], torch.zeros_like(seg_lo[:, :1]))
        tau = torch.maximum(dens_e[:, :-1], dens_e[:, 1:]) * seg_len
        tau_before = torch.cumsum(tau, dim=1) - tau
        active = occ & (tau_before < -math.log(_COARSE_EPS))
    else:
        active = occ
    act_len = torch.where(active, seg_len, torch.zeros_like(seg_len))
    cum = torch.cumsum(act_len, dim=1)  # (R, M)
    total = cum[:, -1]
    step = torch.clamp(total / n_samples, min=min_step)  # (R,)
    k = torch.arange(n_samples, device=dev, dtype=t0.dtype)[None]
    if jitter:
        off = torch.rand(r, n_samples, device=dev, generator=generator, dtype=t0.dtype)
    else:
        off = torch.full((r, n_samples), 0.5, device=dev, dtype=t0.dtype)
    s = (k + off) * step[:, None]  # (R, S) arc length in active space
    valid = s < total[:, None]
    j = torch.searchsorted(cum, s.contiguous(), right=True).clamp(max=m - 1)
    start = torch.gather(cum - act_len, 1, j)
    t = torch.gather(seg_lo, 1, j) + (s - start)
    t = torch.where(valid, t, t0[:, None])
    delta = torch.where(valid, step[:, None].expand(r, n_samples), torch.zeros_like(t))
    return Samples(t, delta, valid)


def march_and_sample(
    rays: Rays,
    grids: Sequence[OccupancyGrid],
    observed: Tensor,
    solid: Sequence[bool],
    *,
    n_samples: int,
    min_step: float,
    near: float,
    far: float,
    grid_transmittance: bool,
) -> tuple[list[Samples], Tensor] | None:
    """Every member's samples for an information render in one compiled pass per ray.

    The same results, bit for bit, as :func:`march_rays`, the never-observed segments of
    ``observed``, :func:`solid_prior` for the members marked ``solid`` (the others exclude
    the unknown segments and see through them) and :func:`sample_rays` without jitter, but
    without the (R, M) march tensors. None where the compiled kernel does not apply (not
    loaded, not the CPU, grids of 2^24 cells or more, any grid with use_native off): then
    take that path.

    Args:
        rays: R rays (float32).
        grids: the members' occupancy grids (one shape).
        observed: (n_cells,) bool observed-voxel mask over that shape.
        solid: per member, whether its prior on never-observed voxels is solid.
        n_samples: S, samples per ray.
        min_step: smallest spacing, metres.
        near: near distance, metres.
        far: far limit, metres.
        grid_transmittance: stop where the grid's density makes the ray opaque.

    Returns:
        Per member its Samples, and the (R,) distance of the first never-observed segment
        (inf: none; the solid members' wall); or None.
    """
    g0 = grids[0]
    dev = rays.origins.device
    if (dev.type != "cpu" or g0.n_cells >= 2**24 or not all(g.use_native for g in grids)
            or rays.origins.dtype != torch.float32):
        return None
    ops = _native.ops()
    if ops is None:
        return None
    t0, t1 = ray_aabb(rays, g0.bounds_min, g0.bounds_max, near, far)
    cs = g0.voxel_size * 0.5
    binaries = torch.stack([g.binary for g in grids])
    densities = (torch.stack([g.density for g in grids]) if grid_transmittance
                 else torch.empty(0))
    t, delta, valid, wall = ops.march_sample(
        rays.origins.contiguous(), rays.directions.contiguous(), t0.contiguous(),
        t1.contiguous(), g0.bounds_min, 1.0 / g0.voxel_size, *g0.shape, cs,
        _march_length(t0, t1, cs), observed.to(dev, torch.bool).reshape(-1).contiguous(), binaries,
        densities, torch.tensor(list(solid), dtype=torch.bool), n_samples, float(min_step),
        bool(grid_transmittance), -math.log(_COARSE_EPS),
    )
    return [Samples(t[k], delta[k], valid[k]) for k in range(len(grids))], wall


def weights_from_density(
    sigma: Tensor, delta: Tensor, transmittance_eps: float, tau_extra: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Rendering weights w_i = T_i (1 - exp(-sigma_i delta_i)) with early termination.

    Args:
        sigma: (R, S) densities, 1/m.
        delta: (R, S) interval lengths, metres (0 for padding).
        transmittance_eps: samples whose incoming transmittance is below this get weight 0.
        tau_extra: (R, S) optional optical depth before each sample from elsewhere (a prior
            on the unknown stretches of the ray in front of it).

    Returns:
        weights (R, S) and incoming transmittance (R, S).
    """
    tau = sigma * delta
    tau_before = torch.cumsum(tau, dim=1) - tau
    if tau_extra is not None:
        tau_before = tau_before + tau_extra
    trans = torch.exp(-tau_before)
    alpha = 1.0 - torch.exp(-tau)
    w = trans * alpha * (trans > transmittance_eps)
    return w, trans


def _finish(
    weights: Tensor, depth_samples: Tensor, color: Tensor, rgb_var: Tensor, acc: Tensor
) -> RenderOutput:
    """RenderOutput from the weights, sample depths and the accumulated colour and classes.

    Shared by the dense and the compact renderer: depth and its along-ray variance, opacity,
    and the class probabilities normalized by the opacity (uniform where nothing is hit).
    """
    opacity = weights.sum(dim=1)
    depth = (weights * depth_samples).sum(dim=1)
    depth_var = (weights * (depth_samples - depth[:, None]) ** 2).sum(dim=1)
    c = acc.shape[-1]
    eps = 1e-6
    semantic = (acc + eps / c) / (opacity[:, None] + eps)
    return RenderOutput(color, depth, semantic, rgb_var, depth_var, opacity.clamp(0.0, 1.0))


def composite(
    weights: Tensor, rgb: Tensor, probs: Tensor, depth_samples: Tensor
) -> RenderOutput:
    """Accumulate per-sample values into per-ray means and along-ray variances.

    Args:
        weights: (R, S) rendering weights.
        rgb: (R, S, 3) sample colours.
        probs: (R, S, C) sample class probabilities.
        depth_samples: (R, S) sample depths along the optical axis, metres.

    Returns:
        The RenderOutput.
    """
    color = (weights[..., None] * rgb).sum(dim=1)
    rgb_var = (weights[..., None] * (rgb - color[:, None]) ** 2).sum(dim=1)
    acc = (weights[..., None] * probs).sum(dim=1)
    return _finish(weights, depth_samples, color, rgb_var, acc)


def render_rays(
    field: Field,
    rays: Rays,
    samples: Samples,
    *,
    transmittance_eps: float = 1e-3,
    compact: bool = False,
    group: int = 4,
    background: Background | None = None,
    prior: UnknownPrior | None = None,
    native: bool = True,
) -> RenderOutput:
    """Volume-render rays through a field.

    Args:
        field: the field (density / heads).
        rays: R rays.
        samples: their samples (R, S).
        transmittance_eps: early-termination threshold on the transmittance.
        compact: inference mode: evaluate the density group by group only on valid samples of
            rays still transparent, and the heads only where the weight exceeds 1e-5.
            False (training, differentiable): density on every valid sample, heads where the
            weight is non-zero; outputs equal a dense evaluation.
        group: samples per group along the ray in compact mode.
        background: composite the remaining transmittance with this background (compact
            mode): depth at `background.t`, unknown colour and class; the outputs are then
            proper distributions (weights sum to 1) and semantics are not renormalised.
        prior: the member's prior on never-observed segments (compact mode; the samples
            must not lie in those segments, see sample_rays' exclude).
        native: let the compiled kernel sum the heads per ray when it is loaded (CPU;
            cfg.native_kernels).

    Returns:
        The RenderOutput (R rays).
    """
    if not compact and (background is not None or prior is not None):
        raise MapperError("background and prior terms are for compact (inference) rendering")
    r, s = samples.t.shape
    dev = rays.origins.device
    pts = rays.origins[:, None, :] + rays.directions[:, None, :] * samples.t[..., None]
    dirs = rays.directions[:, None, :].expand(r, s, 3)
    depth_samples = samples.t * rays.z_scale[:, None]
    c = field.num_classes
    if not compact:
        # Training: every sample, padding included, in one dense (R * S) batch: the shapes
        # never change (no re-planned kernels, no gather/scatter of sample subsets), and
        # padding has delta = 0, hence zero weight and zero gradient.
        sig, geo = field.density(pts.reshape(-1, 3))
        w, _ = weights_from_density(sig.reshape(r, s), samples.delta, transmittance_eps)
        rgb, logits = field.heads(geo, dirs.reshape(-1, 3))
        probs = torch.softmax(logits, dim=-1).reshape(r, s, c)
        return composite(w, rgb.reshape(r, s, 3), probs, depth_samples)
    # Inference: density group by group on the valid samples of rays still transparent.
    # Samples are addressed by their flat index ray * S + sample (index_select and
    # index_copy_ on flat views are several times faster than (ray, sample) indexing).
    sigma = torch.zeros(r, s, device=dev)
    evaluated: list[tuple[Tensor, Tensor, Tensor]] = []
    tau_acc = torch.zeros(r, device=dev)
    limit = -math.log(transmittance_eps)
    p_before = None
    if prior is not None and prior.wall is None:
        # The prior's optical depth along the ray, per march segment and before each sample
        # (a solid prior's wall lies behind every sample: nothing to add in front of them).
        seg_tau = torch.where(prior.unknown, prior.seg_len * prior.density,
                              torch.zeros_like(prior.seg_len))
        seg_excl = torch.cumsum(seg_tau, dim=1) - seg_tau
        j = torch.searchsorted(prior.seg_lo.contiguous(), samples.t.contiguous(), right=True)
        j = (j - 1).clamp(0, prior.seg_lo.shape[1] - 1)
        p_before = torch.gather(seg_excl, 1, j) + torch.gather(seg_tau, 1, j)
    pts_flat = pts.reshape(-1, 3)
    sigma_flat = sigma.view(-1)
    for g0 in range(0, s, group):
        gw = min(s, g0 + group) - g0
        sl = slice(g0, g0 + gw)
        mask = samples.valid[:, sl] & (tau_acc < limit)[:, None]
        if p_before is not None:
            mask = mask & (tau_acc[:, None] + p_before[:, sl] < limit)
        lin = torch.nonzero(mask.reshape(-1)).squeeze(1)  # ray * gw + (sample - g0)
        if lin.numel() == 0:
            break
        ri = torch.div(lin, gw, rounding_mode="floor")
        flat = lin + ri * (s - gw) + g0
        sig, geo = field.density(pts_flat.index_select(0, flat))
        sigma_flat.index_copy_(0, flat, sig)
        evaluated.append((ri, flat, geo))
        tau_acc = tau_acc + (sigma[:, sl] * samples.delta[:, sl]).sum(dim=1)
    w, _ = weights_from_density(sigma, samples.delta, transmittance_eps, p_before)
    w = torch.where(w > 1e-5, w, torch.zeros_like(w))
    if background is not None or prior is not None:
        return _render_open(field, rays, samples, sigma, w, evaluated, depth_samples,
                            transmittance_eps, background, prior, native)
    color = torch.zeros(r, 3, device=dev)
    rgb_var = torch.zeros(r, 3, device=dev)
    acc = torch.zeros(r, c, device=dev)
    heads = _weighted_heads(field, rays, w, evaluated)
    if heads is not None:
        ri, wk, rgb_k, logits_k = heads
        color.index_add_(0, ri, wk[:, None] * rgb_k)
        rgb_var.index_add_(0, ri, wk[:, None] * (rgb_k - color.index_select(0, ri)) ** 2)
        acc.index_add_(0, ri, wk[:, None] * torch.softmax(logits_k, dim=-1))
    return _finish(w, depth_samples, color, rgb_var, acc)


def _weighted_heads(
    field: Field, rays: Rays, w: Tensor, evaluated: list[tuple[Tensor, Tensor, Tensor]]
) -> tuple[Tensor, Tensor, Tensor, Tensor] | None:
    """Heads only where the weight counts (accumulated per ray without (R, S, C) tensors).

    Args:
        field: the field.
        rays: the rays.
        w: (R, S) weights.
        evaluated: per group of the density pass: the ray index (N,), the flat sample index
            ray * S + sample (N,) and the geometry features (N, G) of its evaluated samples.

    Returns:
        ray index (K,), weight (K,), colour (K, 3) and class logits (K, C) of the evaluated
        samples with a positive weight; None when there are none.
    """
    kept = []
    w_flat = w.reshape(-1)
    for ri, flat, geo in evaluated:  # the weighted samples of each group, in their order
        wk = w_flat.index_select(0, flat)
        keep = torch.nonzero(wk > 0).squeeze(1)
        kept.append((ri.index_select(0, keep), wk.index_select(0, keep),
                     geo.index_select(0, keep)))
    if not kept or sum(k[0].numel() for k in kept) == 0:
        return None
    ri, wk, geo = (torch.cat([k[i] for k in kept]) for i in range(3))
    rgb_k, logits_k = field.heads(geo, rays.directions.index_select(0, ri))
    return ri, wk, rgb_k, logits_k


def _accumulate_heads(
    n_rays: int, ri: Tensor, wk: Tensor, rgb: Tensor, logits: Tensor, native: bool = True
) -> tuple[Tensor, Tensor, Tensor]:
    """Per-ray sums of weighted samples: sum w c (R, 3), sum w c^2 (R, 3), sum w p (R, C).

    p = softmax(logits). On the CPU the sums take one pass of the compiled kernel when it
    is loaded and `native` (the same sums, bit for bit), else three index_add_ passes.
    """
    probs = torch.softmax(logits, dim=-1)
    ops = _native.ops() if native and ri.device.type == "cpu" else None
    if ops is not None:
        return ops.accumulate_heads(ri.contiguous(), wk.contiguous(), rgb.contiguous(),
                                    probs.contiguous(), n_rays)
    c = probs.shape[1]
    color = torch.zeros(n_rays, 3, device=ri.device)
    color2 = torch.zeros(n_rays, 3, device=ri.device)
    acc = torch.zeros(n_rays, c, device=ri.device)
    wc = wk[:, None] * rgb
    color.index_add_(0, ri, wc)
    color2.index_add_(0, ri, wc * rgb)
    acc.index_add_(0, ri, wk[:, None] * probs)
    return color, color2, acc


def _render_open(
    field: Field,
    rays: Rays,
    samples: Samples,
    sigma: Tensor,
    w: Tensor,
    evaluated: list[tuple[Tensor, Tensor, Tensor]],
    depth_samples: Tensor,
    transmittance_eps: float,
    background: Background | None,
    prior: UnknownPrior | None,
    native: bool = True,
) -> RenderOutput:
    """Finish a compact render with the prior's segments and the background term.

    Means and variances come from first and second moments over everything the ray can end
    in: field samples, prior segments (unknown colour, uniform classes), the background.
    """
    r = rays.origins.shape[0]
    dev = rays.origins.device
    c = field.num_classes
    heads = _weighted_heads(field, rays, w, evaluated)
    if heads is not None:
        color, color2, acc = _accumulate_heads(r, *heads, native=native)
    else:
        color = torch.zeros(r, 3, device=dev)
        color2 = torch.zeros(r, 3, device=dev)
        acc = torch.zeros(r, c, device=dev)
    w_field = w.sum(dim=1)
    depth = (w * depth_samples).sum(dim=1)
    depth2 = (w * depth_samples * depth_samples).sum(dim=1)
    w_unknown = torch.zeros(r, device=dev)
    if prior is not None and prior.wall is not None:
        # A wall at the first unknown segment takes all the transmittance left.
        hit = torch.isfinite(prior.wall)
        w_unknown = torch.where(hit, (1.0 - w_field).clamp(min=0.0), w_unknown)
        d_wall = torch.where(hit, prior.wall, torch.zeros_like(prior.wall)) * rays.z_scale
        depth = depth + w_unknown * d_wall
        depth2 = depth2 + w_unknown * d_wall * d_wall
    elif prior is not None and prior.density > 0:
        # Field optical depth in front of each segment: that of the samples before it.
        tau_f = sigma * samples.delta
        cum_f = torch.cat([torch.zeros(r, 1, device=dev), torch.cumsum(tau_f, dim=1)], dim=1)
        # (padding samples sit at the ray's entry: move them past everything to keep order)
        t_key = torch.where(samples.valid, samples.t, torch.full_like(samples.t, math.inf))
        n_before = torch.searchsorted(t_key.contiguous(), prior.seg_lo.contiguous())
        f_before = torch.gather(cum_f, 1, n_before)
        seg_tau = torch.where(prior.unknown, prior.seg_len * prior.density,
                              torch.zeros_like(prior.seg_len))
        seg_excl = torch.cumsum(seg_tau, dim=1) - seg_tau
        trans = torch.exp(-(f_before + seg_excl))
        w_seg = trans * (1.0 - torch.exp(-seg_tau)) * (trans > transmittance_eps)
        # Expected termination distance inside a segment of optical depth tau = density * L.
        lam = prior.density
        e = torch.exp(-seg_tau)
        inside = torch.where(
            seg_tau > 1e-4,
            1.0 / lam - prior.seg_len * e / (1.0 - e).clamp(min=1e-12),
            0.5 * prior.seg_len,
        )
        d_seg = (prior.seg_lo + inside) * rays.z_scale[:, None]
        w_unknown = w_seg.sum(dim=1)
        depth = depth + (w_seg * d_seg).sum(dim=1)
        depth2 = depth2 + (w_seg * d_seg * d_seg).sum(dim=1)
    opacity = (w_field + w_unknown).clamp(0.0, 1.0)
    unk = w_unknown
    if background is not None:
        rest = (1.0 - opacity).clamp(min=0.0)
        d_bg = background.t * rays.z_scale
        depth = depth + rest * d_bg
        depth2 = depth2 + rest * (d_bg * d_bg + background.depth_var)
        unk = unk + rest
        total = torch.ones_like(opacity)
    else:
        total = opacity
    color = color + unk[:, None] * UNKNOWN_RGB
    color2 = color2 + unk[:, None] * (UNKNOWN_RGB**2 + UNKNOWN_RGB_VAR)
    acc = acc + unk[:, None] / c
    eps = 1e-6
    # sum w (x - X)^2 about the rendered mean X = sum w x, like the closed renderer (with the
    # background the weights sum to 1 and this is the variance of the ray's distribution).
    depth_var = (depth2 - depth * depth * (2.0 - total)).clamp(min=0)
    rgb_var = (color2 - color * color * (2.0 - total)[:, None]).clamp(min=0)
    if background is not None:
        semantic = acc + eps / c
        semantic = semantic / semantic.sum(dim=-1, keepdim=True)
    else:
        semantic = (acc + eps / c) / (opacity[:, None] + eps)
    return RenderOutput(color, depth, semantic, rgb_var, depth_var, opacity)


__all__ = [
    "UNKNOWN_RGB",
    "UNKNOWN_RGB_VAR",
    "Background",
    "Field",
    "RayMarch",
    "Rays",
    "RenderOutput",
    "Samples",
    "UnknownPrior",
    "camera_rays",
    "composite",
    "march_and_sample",
    "march_rays",
    "pixel_rays",
    "ray_aabb",
    "render_rays",
    "sample_rays",
    "solid_prior",
    "weights_from_density",
]
